"""Learning: the budgeted sparse SVM Γ, the SVC baseline, hyper-parameter search, conservative
calibration, metrics, plots and export to the runtime model file."""

from __future__ import annotations

from multiarm_sca.learning.budgeted_svc import BudgetedSVC
from multiarm_sca.learning.errors import CalibrationError, LearningError, TrainingDataError

__all__ = ["BudgetedSVC", "CalibrationError", "LearningError", "TrainingDataError"]
