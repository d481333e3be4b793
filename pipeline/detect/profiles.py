"""Named parameter profiles shipped in ``pipeline/profiles/*.json`` (full root `Params` files).

``load_profile("sim_tuned")`` -> `Params`; ``list_profiles()`` -> available names;
``load_params_file(path)`` reads a file holding either the root `Params` or only `DetectParams`.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.config import ConfigFileError, Params, load_mapping, validate_mapping
from pipeline.detect.params import DetectParams

PROFILE_DIR = Path(__file__).resolve().parent.parent / "profiles"


def list_profiles() -> list[str]:
    """Names of the bundled profiles (file stems in ``pipeline/profiles``), sorted."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.json"))


def load_params_file(path: str | Path) -> Params:
    """Root `Params` from a JSON/YAML file holding the root model or only `DetectParams`."""
    data = load_mapping(Path(path))
    if data and set(data) <= {"detect", "tracker", "predictor"}:
        return validate_mapping(Params, data, path)
    return Params(detect=validate_mapping(DetectParams, data, path, prefix="detect"))


def load_profile(name: str) -> Params:
    """The bundled profile ``name`` (e.g. ``"sim_tuned"``) as root `Params`.

    Raises ``ConfigFileError`` naming the available profiles when there is no such profile.
    """
    path = PROFILE_DIR / f"{name}.json"
    if not path.is_file():
        raise ConfigFileError(f"unknown profile {name!r}; available: {', '.join(list_profiles()) or 'none'}")
    return load_params_file(path)
