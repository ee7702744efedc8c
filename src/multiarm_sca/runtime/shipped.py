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
other model file of another scene. A model argument is resolved to its file by
:func:`multiarm_sca.runtime.model_names.resolve_model_path` (a file first, then a shipped
name).
"""

from __future__ import annotations

from multiarm_sca.runtime.errors import ModelFormatError
from multiarm_sca.runtime.gamma import load_model
from multiarm_sca.runtime.model_names import (
    SUFFIX,
    is_shipped_name,
    pair_names,
    resolve_model_path,
    shipped_model_names,
    shipped_model_path,
)
from multiarm_sca.scene.scene import Scene

__all__ = [
    "SUFFIX",
    "is_shipped_name",
    "resolve_model_path",
    "shipped_model_names",
    "shipped_model_path",
    "shipped_models",
]


def shipped_models(scene: Scene, precision: str = "float64") -> list:
    """Every shipped model of ``scene`` (one per arm pair), checked against it.

    Raises:
        ModelFormatError: no model is shipped for the scene's name, or a file does not match
            the scene (e.g. other robot description files: the fingerprint differs).
    """
    names = pair_names(scene.name)
    if not names:
        available = ", ".join(shipped_model_names()) or "none"
        raise ModelFormatError(
            scene.name, f"no shipped model for this scene (shipped: {available})"
        )
    return [load_model(shipped_model_path(n), scene, precision=precision) for n in names]
