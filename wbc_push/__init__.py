"""wbc_push: a push-recovery whole-body controller for humanoid robots.

Implements Chang, Huang, Hsu, Cheng, "Humanoid Robot Push-Recovery Strategy Based on CMP Criterion and
Angular Momentum Regulation" as tasks of a whole-body inverse-dynamics QP on Pinocchio, simulated in MuJoCo.
"""

import os

# Headless by default: MuJoCo picks its GL backend at import; EGL renders on the CPU without a display.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
