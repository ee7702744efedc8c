"""Where a model comes from: a file path or the name of a model shipped with the package.

Every command and function that takes a model (``load_model``, ``read_model_file``,
``simulate --model``, ``evaluate --model``, ``bench --model``, …) goes through
:func:`resolve_model_path`: an existing file is that file; otherwise a shipped name
(``panda-pair``, ``baxter``, ``panda-trio-a-b``) is the shipped file of that name; anything
else is an error that lists the shipped names.

The shipped files are ``multiarm_sca/models/<name>.npz`` (see :mod:`multiarm_sca.runtime.shipped`
for what they are). This module imports nothing of the runtime but its errors, so that every
reader can use it.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from multiarm_sca.runtime.errors import ModelFormatError

SUFFIX = ".npz"


def _folder() -> Path:
    return Path(str(resources.files("multiarm_sca") / "models"))


def shipped_model_names() -> list[str]:
    """Names of the shipped models (file names without ``.npz``), sorted."""
    folder = _folder()
    if not folder.is_dir():
        return []
    return sorted(p.name[: -len(SUFFIX)] for p in folder.iterdir() if p.name.endswith(SUFFIX))


def pair_names(scene_name: str) -> list[str]:
    """The shipped models of the scene ``scene_name``: its own name (two arms) or
    ``<scene>-<a>-<b>`` for each arm pair."""
    return [n for n in shipped_model_names() if n == scene_name or n.startswith(f"{scene_name}-")]


def _shipped_list() -> str:
    return ", ".join(shipped_model_names()) or "none"


def shipped_model_path(name: str) -> Path:
    """The file of the shipped model ``name``.

    Raises:
        ModelFormatError: no shipped model has that name (the message lists them, and the
            pair models when ``name`` is a scene with more than two arms).
    """
    if name not in shipped_model_names():
        pairs = pair_names(name)
        hint = f"; its pairs are {', '.join(pairs)}" if pairs else ""
        raise ModelFormatError(
            name, f"no shipped model of that name{hint} (shipped: {_shipped_list()})"
        )
    return _folder() / f"{name}{SUFFIX}"


def looks_like_name(path: str | Path) -> bool:
    """True if ``path`` is written as a bare name (no folder, no ``.npz``), not as a path."""
    text = str(path)
    return bool(text) and "/" not in text and "\\" not in text and not text.endswith(SUFFIX)


def is_shipped_name(path: str | Path) -> bool:
    """True if ``path`` is not an existing file but the name of a shipped model (or of a scene
    with shipped pair models)."""
    if Path(path).exists() or not looks_like_name(path):
        return False
    text = str(path)
    return text in shipped_model_names() or bool(pair_names(text))


def resolve_model_path(path: str | Path) -> Path:
    """The file a model argument names: ``path`` itself if it exists, else the shipped model
    of that name.

    Raises:
        ModelFormatError: ``path`` is neither an existing file nor a shipped model name (the
            message lists the shipped names); a path written with a folder or ``.npz`` is
            "no such file".
    """
    p = Path(path)
    if p.is_file():
        return p
    if p.exists():
        raise ModelFormatError(p, "is not a file")
    if is_shipped_name(path):
        return shipped_model_path(str(path))
    if looks_like_name(path):
        raise ModelFormatError(
            p, f"not a file, nor the name of a shipped model (shipped: {_shipped_list()})"
        )
    raise ModelFormatError(p, "no such file")
