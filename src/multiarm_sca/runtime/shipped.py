"""The Γ models shipped with the package, for the built-in scenes.

Each file in ``multiarm_sca/models/`` is a calibrated model of one arm pair, named after its
scene (``panda-pair``, ``baxter``) or, for scenes with more than two arms, after the scene and
the pair (``panda-trio-a-b``). Its metadata records how it was made: ``command`` (the
``multiarm-sca train`` line), ``dataset_command`` (the ``dataset generate`` line of its
training set), ``dataset_seed``, the held-out metrics and the calibration.

```python
scene = load_scene("panda-pair")
model = load_model("panda-pair", scene)           # a shipped name works where a path does
models = shipped_models(scene)                     # every pair of the scene (panda-trio: 3)
```

A shipped model is valid for the scene it was trained on, identified by its fingerprint (URDF
and mesh contents included): with other robot description files it is refused like any
other model file of another scene.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from multiarm_sca.runtime.errors import ModelFormatError
from multiarm_sca.scene.scene import Scene

SUFFIX = ".npz"


def _folder() -> Path:
    return Path(str(resources.files("multiarm_sca") / "models"))


def shipped_model_names() -> list[str]:
    """Names of the shipped models (file names without ``.npz``), sorted."""
    folder = _folder()
    if not folder.is_dir():
        return []
    return sorted(p.name[: -len(SUFFIX)] for p in folder.iterdir() if p.name.endswith(SUFFIX))


def _pair_names(scene_name: str) -> list[str]:
    names = shipped_model_names()
    return [n for n in names if n == scene_name or n.startswith(f"{scene_name}-")]


def shipped_model_path(name: str) -> Path:
    """The file of the shipped model ``name``.

    Raises:
        ModelFormatError: no shipped model has that name (the message lists them).
    """
    if name not in shipped_model_names():
        pairs = _pair_names(name)
        hint = f"; its pairs are {', '.join(pairs)}" if pairs else ""
        available = ", ".join(shipped_model_names()) or "none"
        raise ModelFormatError(name, f"no shipped model of that name{hint} (shipped: {available})")
    return _folder() / f"{name}{SUFFIX}"


def is_shipped_name(path: str | Path) -> bool:
    """True if ``path`` is not an existing file but the name of a shipped model (or of a scene
    with shipped pair models)."""
    text = str(path)
    if Path(text).exists() or "/" in text or text.endswith(SUFFIX):
        return False
    return text in shipped_model_names() or bool(_pair_names(text))


def shipped_models(scene: Scene, precision: str = "float64") -> list:
    """Every shipped model of ``scene`` (one per arm pair), checked against it.

    Raises:
        ModelFormatError: no model is shipped for the scene's name, or a file does not match
            the scene (e.g. other robot description files: the fingerprint differs).
    """
    from multiarm_sca.runtime.gamma import load_model

    names = _pair_names(scene.name)
    if not names:
        available = ", ".join(shipped_model_names()) or "none"
        raise ModelFormatError(
            scene.name, f"no shipped model for this scene (shipped: {available})"
        )
    return [load_model(shipped_model_path(n), scene, precision=precision) for n in names]
