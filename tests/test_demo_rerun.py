"""make demo runs again over its own previous output: a file the previous demo wrote (its index.md
names it as an --out) is replaced, a user's file at the same place is not (a second run used to stop
at fit-vibration's existing frequencies.csv)."""

import pytest

from longreach.demo import Story, calibration_story


def test_the_calibration_story_runs_again_over_its_own_files_only(tmp_path):
    for _ in range(2):
        s = Story(tmp_path, live=False)
        calibration_story(s)  # a step that fails raises SystemExit naming it
        assert s.sections and all(lines for _, lines in s.sections)
        s.write_index()
    (tmp_path / "index.md").unlink()  # the table is no longer one the demo says it wrote: a user's
    freq = tmp_path / "calibration" / "frequencies.csv"
    theirs = freq.read_bytes() if freq.exists() else None
    with pytest.raises(SystemExit, match="exists; pass --overwrite"):
        calibration_story(Story(tmp_path, live=False))
    if theirs is not None:
        assert freq.read_bytes() == theirs
