"""CoFree: dual-arm collision geometry and safety tools.

`cofree.Robot` is the same geometry core the `cofreed` daemon runs every control cycle:
forward kinematics, signed minimum distances (m) over the enabled body pairs, and horizon
labels (contact, minimum distance, time to contact) of action chunks. Batch calls release
the GIL and use all cores. `cofree.Pipeline` is the daemon's control step (candidates, risk,
hysteresis gate, barrier-QP recovery) for gating your own simulator. `cofree.RiskModel`
scores chunks with the learned ONNX estimator through the daemon's own inference code.

Units everywhere: metres, radians, seconds (``d_min_mm`` is in millimetres, as its name says).
"""

from ._native import (
    CLOSING_M,
    Pipeline,
    RiskModel,
    Robot,
    __version__,
    candidate_actions,
    shipped_model_texts,
)

__all__ = [
    "CLOSING_M",
    "Pipeline",
    "RiskModel",
    "Robot",
    "__version__",
    "candidate_actions",
    "shipped_model_texts",
]
