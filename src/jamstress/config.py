"""Run configurations (TOML) validated with pydantic; a bad value is a one-line error naming the key."""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_serializer, model_validator

from .errors import JamstressError, one_line
from .model import HertzMindlin
from .packing import Packing
from .protocols import CompressSettings


class PackingConfig(BaseModel):
    """The random dilute start (DESIGN.md §2.1, §2.9)."""

    model_config = ConfigDict(extra="forbid")
    n: int = Field(2000, gt=1)
    packing_fraction: float = Field(0.3, gt=0, lt=0.55, description="dilute start: random, no contact")
    seed: int = 1
    radii: tuple[float, float] = (0.35, 0.49)
    fractions: tuple[float, float] = (0.5, 0.5)
    walled: bool = Field(False, description="inside four walls (the biaxial apparatus) instead of periodic")

    def build(self, seed: int | None = None) -> Packing:
        """The random contact-free start (``Packing.random``); ``seed`` replaces the configured one."""
        return Packing.random(n=self.n, packing_fraction=self.packing_fraction, seed=self.seed if seed is None else seed,
                              radii=self.radii, fractions=self.fractions, walled=self.walled)


class _ModelConfigBase(BaseModel):
    """HertzMindlin's fields as a pydantic model: its types and defaults, its validation (``build``)."""

    model_config = ConfigDict(extra="forbid")

    def build(self) -> HertzMindlin:
        return HertzMindlin(**dict(self))

    @model_validator(mode="after")
    def _valid(self):
        self.build()  # HertzMindlin's own checks: a one-line JamstressError naming the field
        return self

    @model_serializer(mode="wrap")
    def _as_model_dict(self, handler):
        """The keys of ``HertzMindlin.to_dict``: a viscoelastic model has no restitution keys (older records)."""
        return {k: v for k, v in handler(self).items() if k in self.build().to_dict()}


# one schema: the fields, types and defaults are HertzMindlin's (model.py), nothing is restated here
ModelConfig = create_model(
    "ModelConfig", __base__=_ModelConfigBase, __module__=__name__,
    **{f.name: (typing.get_type_hints(HertzMindlin)[f.name], f.default) for f in dataclasses.fields(HertzMindlin)})
ModelConfig.__doc__ = "HertzMindlin parameters ([model] of a run file), with HertzMindlin's meaning and checks."


class RunConfig(BaseModel):
    """``jamstress compress --config run.toml``: tables [packing], [model], [compress] and ``out``."""

    model_config = ConfigDict(extra="forbid")
    out: str = "packing.h5"
    checkpoint: str | None = None
    checkpoint_interval: float = Field(300.0, gt=0, description="seconds between checkpoints")
    packing: PackingConfig = PackingConfig()
    model: ModelConfig = ModelConfig()
    compress: CompressSettings = CompressSettings()


def load_run_config(path, overrides: dict | None = None) -> RunConfig:
    """Read and validate a TOML run file; ``overrides`` (nested dicts) replace values from the file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise JamstressError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise JamstressError(f"{path}: not valid TOML ({exc})") from None
    for key, value in (overrides or {}).items():
        if isinstance(value, dict):
            data.setdefault(key, {}).update(value)
        else:
            data[key] = value
    try:
        return RunConfig(**data)
    except ValidationError as exc:
        raise one_line(exc, str(path)) from None
