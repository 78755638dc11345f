"""Where the bundled configuration files are: `configs/` beside the packages."""

from __future__ import annotations

from pathlib import Path

from ude_offboard.errors import ConfigError

CONFIGS_DIR = Path(__file__).resolve().parents[1] / "configs"


def default_config_path() -> Path:
    return CONFIGS_DIR / "mambo.toml"


def scenario_path(name_or_path: str) -> Path:
    """A scenario file by path, or by bare name from configs/scenarios ("case2_wind")."""
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.exists():
        return p
    bundled = CONFIGS_DIR / "scenarios" / f"{p.stem}.toml"
    if bundled.exists():
        return bundled
    known = sorted(q.stem for q in (CONFIGS_DIR / "scenarios").glob("*.toml"))
    raise ConfigError("scenario", f"a TOML file or one of {known}", name_or_path)
