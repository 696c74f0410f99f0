"""Onto the vehicle: .param export for the applet and the fork, the onboard Lua applet."""
