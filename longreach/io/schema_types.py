"""The building blocks of the TOML schemas: a strict table and the number types they use."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field


class _Table(BaseModel):
    """A TOML table: unknown keys refused, types strict, numbers finite."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


def _listify(v):
    # a single number where a list of numbers is allowed (EI_scale = 2.0)
    return [v] if isinstance(v, (int, float)) and not isinstance(v, bool) else v


Finite = float
Positive = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]
AnyFloat = Annotated[float, Field(allow_inf_nan=True)]  # a CI may honestly reach ∞
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]
NonNegInt = Annotated[int, Field(ge=0)]
PosInt = Annotated[int, Field(ge=1)]
Numbers = Annotated[list[float], Field(min_length=1)]
PositiveNumbers = Annotated[list[Positive], Field(min_length=1)]
NumbersOrOne = Annotated[list[float], BeforeValidator(_listify)]
PositiveOrOne = Annotated[list[Positive], BeforeValidator(_listify)]
