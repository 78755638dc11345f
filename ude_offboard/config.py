"""Configuration files: TOML -> frozen, validated ControllerParams (see control/params.py).

The only module that reads config files. The bundled configs (`configs/` at the top of the
repository, installed as package data `ude_offboard/configs`) are found through
importlib.resources, so a wheel installed anywhere finds them.
"""

from __future__ import annotations

import hashlib
import os
import string
import tomllib
from functools import lru_cache
from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from ude_offboard.control.params import ControllerParams, params_from_dict
from ude_offboard.errors import ConfigError

DEFAULT_VEHICLE = "mambo"
DEFAULT_PRESET = "default"
DEFAULT_SCENARIO = "case2_wind"


def _configs() -> Traversable:
    return files("ude_offboard") / "configs"


def bundled_config(name: str = DEFAULT_VEHICLE) -> Path:
    """The path of a bundled vehicle config by name ("mambo" -> configs/mambo.toml)."""
    entry = _configs() / f"{Path(name).stem}.toml"
    if not entry.is_file():
        known = sorted(e.name.removesuffix(".toml") for e in _configs().iterdir()
                       if e.name.endswith(".toml"))
        raise ConfigError("config", f"a TOML file or one of {known}", name)
    return Path(str(entry))


def scenario_path(name_or_path: str) -> Path:
    """A scenario file by path, or by bare name from configs/scenarios ("case2_wind")."""
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.exists():
        return p
    scenarios = _configs() / "scenarios"
    bundled = scenarios / f"{p.stem}.toml"
    if bundled.is_file():
        return Path(str(bundled))
    known = sorted(e.name.removesuffix(".toml") for e in scenarios.iterdir()
                   if e.name.endswith(".toml"))
    raise ConfigError("scenario", f"a TOML file or one of {known}", name_or_path)


def read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as a dict; unreadable, binary or malformed files are ConfigErrors."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(str(p), "a readable TOML file", e.strerror or str(e)) from None
    except UnicodeDecodeError:
        raise ConfigError(str(p), "a UTF-8 TOML file", "binary data") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(p), "valid TOML", str(e)) from None


def load_params(path: str | Path, preset: str = DEFAULT_PRESET,
                controller: str | None = None) -> ControllerParams:
    """Read a config file (e.g. configs/mambo.toml) and resolve one gain preset.

    `controller` ("ude" | "hybrid") overrides the preset's. Raises ConfigError naming the
    dotted key on any missing, mistyped, out-of-range or unknown entry."""
    return params_from_dict(read_toml(path), preset=preset, controller=controller)


@lru_cache(maxsize=32)
def bundled_params(preset: str = DEFAULT_PRESET, controller: str | None = None,
                   vehicle: str = DEFAULT_VEHICLE) -> ControllerParams:
    """A preset of a bundled config (by default the Mambo's `default` preset). The records
    are frozen, so one read of each bundled file serves every caller."""
    return load_params(bundled_config(vehicle), preset=preset, controller=controller)


def resolve_params(config_path: str | None, preset: str = DEFAULT_PRESET,
                   controller: str | None = None) -> ControllerParams:
    """`--config` (a path, or a bundled config's name; none: the Mambo) and `--preset`."""
    if config_path is None:
        path = bundled_config()
    elif Path(config_path).suffix == ".toml" or Path(config_path).exists():
        path = Path(config_path)
    else:
        path = bundled_config(config_path)
    return load_params(path, preset=preset, controller=controller)


# MAVLink 2 signing keys, for both ends (the companion's Link and sim_vehicle): a file holding
# the 32-byte secret as 64 hex digits, named by `--signing-key-file PATH` or the environment
# variable UDE_SIGNING_KEY_FILE. The key is never logged: a signed flight's log says only that
# it was signed, and the first 8 hex digits of the key's SHA-256 (`key_fingerprint`).
KEY_FILE_ENV = "UDE_SIGNING_KEY_FILE"
KEY_BYTES = 32


def key_file_from(arg: str | None) -> str | None:
    """The key file the user named: the option, else the environment variable, else None."""
    return arg if arg else (os.environ.get(KEY_FILE_ENV) or None)


def read_signing_key(path: str | Path) -> bytes:
    """The 32-byte key in `path` (64 hex digits, surrounding white space allowed)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii").strip()
    except OSError as e:
        raise ConfigError("--signing-key-file", "a readable key file", f"{p}: "
                          f"{e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ConfigError("--signing-key-file", "64 hex digits", f"{p}: binary data") from None
    if len(text) != 2 * KEY_BYTES or any(c not in string.hexdigits for c in text):
        raise ConfigError("--signing-key-file", f"{2 * KEY_BYTES} hex digits (a 32-byte key)",
                          f"{p}: {len(text)} characters")
    return bytes.fromhex(text)


def key_fingerprint(key: bytes) -> str:
    """A short, non-secret name of a key: the first 8 hex digits of its SHA-256."""
    return hashlib.sha256(key).hexdigest()[:8]
