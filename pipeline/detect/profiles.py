"""Named parameter profiles shipped in ``pipeline/profiles/*.json`` (root `Params` files).

``load_profile("dissertation")`` -> `Params`; ``list_profiles()`` -> available names (the app
offers each as a preset); ``load_params_file(path)`` reads a file holding either the root
`Params` or only `DetectParams`; ``load_params_arg(text)`` takes a file path or a profile name
(what ``--params`` accepts). Bundled: ``dissertation`` (the published method), ``tracking_tuned``
(the package defaults written out) and ``sim_tuned`` (detection only); written by
`pipeline.detect.make_profiles`.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import ValidationError

from pipeline.config import (
    ConfigFileError,
    Params,
    check_file_fields,
    describe_validation,
    load_mapping,
)
from pipeline.detect.params import DetectParams

PROFILE_DIR = Path(__file__).resolve().parent.parent / "profiles"


def list_profiles() -> list[str]:
    """Names of the bundled profiles (file stems in ``pipeline/profiles``), sorted."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.json"))


ROOT_KEYS = frozenset(Params.model_fields)


def load_params_file(path: str | Path) -> Params:
    """Root `Params` from a JSON/YAML file holding the root model (``detect``, ``tracker``,
    ``predictor``) or only `DetectParams` (a detection-only file, read as the detect block).

    A file is detection-only when none of its top-level keys is a root key and at least one is
    a `DetectParams` field; otherwise it is validated as the root model, so a typo at the top
    level (``detcet``) is reported there. Errors name the file and the field as written in it;
    file fields that name missing files are refused (`check_file_fields`).
    """
    data = load_mapping(Path(path))
    keys = set(data)
    if keys and not keys & ROOT_KEYS and keys & set(DetectParams.model_fields):
        try:
            detect = DetectParams.model_validate(data)
        except ValidationError as exc:
            raise ConfigFileError(
                f"{path}: invalid parameters (a detection-only file, read as the detect block): "
                f"{describe_validation(exc)}"
            ) from exc
        return check_file_fields(Params(detect=detect), path)
    try:
        params = Params.model_validate(data)
    except ValidationError as exc:
        hint = ""
        unknown = sorted(keys - ROOT_KEYS)
        if unknown:
            hint = (
                f"; the top-level keys of a params file are {', '.join(Params.model_fields)} "
                f"(a detection-only file has DetectParams' keys: {', '.join(DetectParams.model_fields)})"
            )
        raise ConfigFileError(f"{path}: invalid parameters: {describe_validation(exc)}{hint}") from exc
    return check_file_fields(params, path)


def load_profile(name: str) -> Params:
    """The bundled profile ``name`` (e.g. ``"sim_tuned"``) as root `Params`.

    Raises ``ConfigFileError`` naming the available profiles when there is no such profile.
    """
    path = PROFILE_DIR / f"{name}.json"
    if not path.is_file():
        raise ConfigFileError(f"unknown profile {name!r}; available: {', '.join(list_profiles()) or 'none'}")
    return load_params_file(path)


def load_params_arg(value: str | Path) -> Params:
    """``--params`` of the commands: a params file (`load_params_file`) or, when no such file
    exists and the text has no path separator or suffix, the bundled profile of that name
    (`load_profile`, e.g. ``dissertation``). The error names both readings when neither fits."""
    path = Path(value)
    if path.exists() or path.suffix or len(path.parts) > 1:
        return load_params_file(path)
    if str(value) in list_profiles():
        return load_profile(str(value))
    raise ConfigFileError(
        f"{value}: no such params file, and no bundled profile of that name "
        f"(profiles: {', '.join(list_profiles())})"
    )
