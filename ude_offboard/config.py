"""Configuration files: TOML -> frozen, validated ControllerParams (see control/params.py)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

from ude_offboard.errors import ConfigError

if TYPE_CHECKING:
    from ude_offboard.control.params import ControllerParams


def load_params(path: str | Path, preset: str = "default",
                controller: str | None = None) -> ControllerParams:
    """Read a config file (e.g. configs/mambo.toml) and resolve one gain preset.

    `controller` ("ude" | "hybrid") overrides the preset's. Raises ConfigError naming the
    dotted key on any missing, mistyped, out-of-range or unknown entry."""
    # Imported here: ude_offboard.control re-exports this function.
    from ude_offboard.control.params import params_from_dict

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(str(p), "a readable TOML file", e.strerror or str(e)) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(p), "valid TOML", str(e)) from None
    return params_from_dict(doc, preset=preset, controller=controller)
