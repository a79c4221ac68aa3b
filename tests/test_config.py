"""TOML -> frozen dataclass configs: unknown keys, wrong types and bad values are one clear error."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from memphis_sumo.config import from_dict, load_config, save_toml, to_dict
from memphis_sumo.errors import UserError


@dataclass(frozen=True)
class Inner:
    mode: Literal["circuit", "network"] = "circuit"
    via: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class Outer:
    steps: int = 10
    rate: float = 0.5
    name: str = "x"
    path: Path | None = None
    inner: Inner = field(default_factory=Inner)

    def validate(self) -> None:
        if self.steps <= 0:
            raise ValueError(f"steps must be > 0, got {self.steps}")


def test_round_trip_through_toml(tmp_path: Path) -> None:
    cfg = Outer(steps=3, rate=2, path=Path("a/b"), inner=Inner("network", ((1.0, 2.0),)))
    save_toml(tmp_path / "c.toml", to_dict(cfg))
    loaded = load_config(Outer, tmp_path / "c.toml")
    assert loaded == cfg
    assert isinstance(loaded.rate, float)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"stepz": 1}, "cfg: unknown key 'stepz'"),
        ({"steps": "3"}, "cfg.steps: expected an integer"),
        ({"steps": True}, "cfg.steps: expected an integer"),
        ({"rate": "fast"}, "cfg.rate: expected a number"),
        ({"inner": {"mode": "grid"}}, "cfg.inner.mode: expected one of 'circuit', 'network'"),
        ({"inner": {"via": [[1.0]]}}, "cfg.inner.via[0]: expected a list of 2 items"),
        ({"inner": 3}, "cfg.inner: expected a table"),
        ({"steps": 0}, "cfg: steps must be > 0"),
    ],
)
def test_bad_values_name_the_field(data: dict, message: str) -> None:
    with pytest.raises(UserError) as exc:
        from_dict(Outer, data, "cfg")
    assert str(exc.value).startswith(message)


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="file not found"):
        load_config(Outer, tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("steps = = 3\n")
    with pytest.raises(UserError, match="bad.toml: not valid TOML"):
        load_config(Outer, bad)
