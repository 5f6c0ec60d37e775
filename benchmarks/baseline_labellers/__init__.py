"""The baseline clearance labellers of `baselines.py`: the scene read from the URDF and SRDF
(`scene`), PyBullet (`pybullet_labeller`) and python-fcl (`fcl_labeller`)."""

from .fcl_labeller import FclLabeller
from .pybullet_labeller import PyBulletLabeller
from .scene import Body, Joint, Scene, load_scene

__all__ = ["Body", "FclLabeller", "Joint", "PyBulletLabeller", "Scene", "load_scene"]
