"""Settings: what a user types -> the parameters of a run, validated once (no JAX).

    compose(...)        airframe profile + scenario + modes + explicit settings -> Composed (compose.py)
    check(settings)     ranges, checks across fields, members of switches and enumerations
    Given, Composed, SettingsError, check_members, members, check_points

The names a user types (names.py: SWEEPABLE, MODES, SCENARIOS, NAME=VALUE settings), the grounds
beneath every run (ground.py), the airframe profiles (airframe.py), ArduPilot's parameter names in
the model's terms (ardupilot.py), the injection paths (paths.py) and the members of switches and
enumerations (members.py) live here too.
"""

from swingjax.settings.compose import Composed, Given, check, check_points, compose
from swingjax.settings.members import check_all_members, check_members, members
from swingjax.settings.names import SettingsError

__all__ = ["Composed", "Given", "SettingsError", "check", "check_all_members", "check_members", "check_points",
           "compose", "members"]
