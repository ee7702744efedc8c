"""Run time: the Γ evaluator (reads exported model files) and the self-collision QP controller.

Imports numpy, pinocchio and proxsuite only (and :mod:`multiarm_sca.scene`): this is what a
robot computer loads.

```python
model = load_model("models/m.npz", scene)      # GammaModel, checked against the scene
model = load_model("panda-pair", scene)        # or a model shipped with the package
ctrl = SelfCollisionController(scene, [model], dt=0.002)
res = ctrl.step(q, xdot_des)                    # xdot_des (n_arms, 3); res.qdot, res.status
```
"""

from __future__ import annotations

from multiarm_sca.runtime.barrier import BarrierSettings
from multiarm_sca.runtime.clearance import ClearanceModel, load_clearance_model
from multiarm_sca.runtime.clearance_file import ClearanceModelFile
from multiarm_sca.runtime.controller import (
    SelfCollisionController,
    StepResult,
    StepStatus,
    StepTimings,
)
from multiarm_sca.runtime.errors import ControllerError, ModelFormatError
from multiarm_sca.runtime.gamma import GammaModel, load_model
from multiarm_sca.runtime.limits import VelocityBounds
from multiarm_sca.runtime.loop import (
    CommandWatchdog,
    JointCommand,
    JointMap,
    JointMapError,
    JointState,
    StatusHandler,
)
from multiarm_sca.runtime.model_file import (
    ModelFile,
    read_any_model_file,
    read_model_file,
    save_model,
)
from multiarm_sca.runtime.nearfield import NearField, NearFieldState
from multiarm_sca.runtime.qp import ControlQP, build_fallback_qp, build_qp
from multiarm_sca.runtime.safety import (
    DEFAULT_SAFETY,
    SafetyPreset,
    safety_controller,
    safety_preset,
)
from multiarm_sca.runtime.settings import ControllerSettings
from multiarm_sca.runtime.shipped import shipped_model_names, shipped_model_path, shipped_models
from multiarm_sca.runtime.solver import DenseQPSolver, SolveResult

__all__ = [
    "DEFAULT_SAFETY",
    "BarrierSettings",
    "ClearanceModel",
    "ClearanceModelFile",
    "CommandWatchdog",
    "ControlQP",
    "ControllerError",
    "ControllerSettings",
    "DenseQPSolver",
    "GammaModel",
    "JointCommand",
    "JointMap",
    "JointMapError",
    "JointState",
    "ModelFile",
    "ModelFormatError",
    "NearField",
    "NearFieldState",
    "SafetyPreset",
    "SelfCollisionController",
    "SolveResult",
    "StatusHandler",
    "StepResult",
    "StepStatus",
    "StepTimings",
    "VelocityBounds",
    "build_fallback_qp",
    "build_qp",
    "load_clearance_model",
    "load_model",
    "read_any_model_file",
    "read_model_file",
    "safety_controller",
    "safety_preset",
    "save_model",
    "shipped_model_names",
    "shipped_model_path",
    "shipped_models",
]
