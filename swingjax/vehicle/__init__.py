"""Onto the vehicle: airframe profiles, .param export for the applet and the fork, the onboard Lua applet."""
