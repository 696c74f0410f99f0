"""The help of the command-line flags that several commands share (or that are too long to read
inline): one text per flag, built from the names the package defines, so cli.py only declares. No JAX."""

from swingjax.settings import airframe as _airframe, ground as _ground
from swingjax.settings.names import SCENARIO_WINDOW_S, WINDOW_S

AIRFRAME_HELP = (f"airframe profile: a .toml file or a shipped name (airframes/: {', '.join(_airframe.shipped())}); "
                 "default the ground's")
GROUND_HELP = ("what the run stands on where no flag says otherwise (airframe, observer tuning, scenario): "
               + "; ".join(f"{k} = {g.title}" for k, g in _ground.GROUNDS.items()) + f" (default {_ground.DEFAULT})")
SCENARIO_HELP = ("pump-release (the motion-capture flights' pumped swing, measured from the let-go; the default "
                 "ground's), hover-kick (a kick on the payload), or the paper's zigzag path")
INJECT_HELP = ("where the correction enters: accel = the Lua applet's acceleration offset (the default; "
               "what --target applet flies), attitude = the attitude target (see --corr-mode)")
CORR_MODE_HELP = ("attitude injection (implies --inject attitude): fork = multiplied into the target every "
                  "400 Hz loop, the authors' fork (what --target obs-fork flies); shaped = after input shaping; "
                  "desired = before input shaping")
LEAN_FEEDBACK_HELP = ("a lean_feedback study's results folder (its summary.csv: swingjax run "
                      "studies/lean_feedback.toml) that gives the |G| up to which the model damps; "
                      "default the committed results/lean_feedback")
WINDOW_HELP = (f"evaluation window after control ON (pump-release: the let-go) [s]; default {WINDOW_S:g} ("
               + ", ".join(f"{k} {v:g}" for k, v in SCENARIO_WINDOW_S.items()) + ") or what the run leaves")
DEVICE_HELP = "where the rollouts run (default: JAX's default device, the GPU where JAX has one)"
IMPL_HELP = ("MJX's implementation: jax (the default everywhere) or warp (NVIDIA Warp kernels; needs warp-lang: "
             "pip install 'mujoco-mjx[warp]')")
