"""The simulator: parameter pytrees, frames, the MJCF plant, flight stack, sensors, observer, damper, scenarios and the closed-loop rollout."""
