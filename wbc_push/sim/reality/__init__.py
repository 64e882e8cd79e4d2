"""Reality in the simulator: sensor, latency, actuator and model errors a real robot has and the model not.

One module per effect: `imu` (attitude filter, gyro, accelerometer), `torque` (current-based tau_est),
`encoder`, `latency` (state and command), `actuator` (strength, drive gains, friction, armature), `mismatch`
(link masses and COMs, payload, floor friction); `profile` reads the ranges (`wbc_push/reality/<name>.toml`),
`draw` draws one trial's values from its seed, `robot` puts them into a `Simulation`. See docs/sim2real.md.
"""

from wbc_push.sim.reality.draw import RealityParams, draw_reality, streams
from wbc_push.sim.reality.profile import PARAMETERS, RealityProfile, load_profile

__all__ = ["PARAMETERS", "RealityParams", "RealityProfile", "draw_reality", "load_profile", "streams"]
