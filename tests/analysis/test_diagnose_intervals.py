"""diagnose searches with linearised intervals and reports the chosen model's honest ones."""

import numpy as np

from longreach.analysis.diagnose import diagnose
from longreach.analysis.measurements import measurements_from_frame
from longreach.analysis.simulate import simulate_deflection
from longreach.physics import BoomModel


def test_the_chosen_model_has_profile_intervals_where_confounded():
    truth = BoomModel("static", end_mass=0.5, rho=0.188, params={"gravity_bending": {"EI": 91.246}}).with_effect(
        "shoulder_compliance", {"k": 600.0})
    data = measurements_from_frame(simulate_deflection(truth, seed=4))
    d = diagnose(data, BoomModel("static", end_mass=0.5, rho=0.188), cv="none")
    assert d.selected == ["shoulder_compliance"]
    k = d.final.param("shoulder_compliance.k")
    ei = d.final.param("gravity_bending.EI")
    # EI and the shoulder spring trade off (|r| > 0.9): both profiled, and the truth inside
    assert abs(d.final.corr[0, 1]) > 0.9
    assert k.ci_method == "profile" and ei.ci_method == "profile"
    assert k.ci95[0] <= 600.0 <= k.ci95[1] and ei.ci95[0] <= 91.246 <= ei.ci95[1]
    # the same optimum as the search found
    search = data.fit(d.final.model)
    np.testing.assert_allclose([p.value for p in search.params], [p.value for p in d.final.params], rtol=1e-6)
    assert d.to_dict()["params"]["shoulder_compliance.k"]["ci_method"] == "profile"
