"""swingjax: batched MuJoCo-MJX studies of an EKF payload-swing damper for ArduPilot multirotors.

The public API, in the order data flows (each name is imported on first use, so `import swingjax`
loads no JAX; the simulating ones load it when called for):

    SimParams, ParamError            every parameter with unit and range (sim/params.py)
    compose, check, Given, Composed, SettingsError
                                     the one composer: airframe profile + scenario + overrides
                                     -> validated parameters (settings/)
    load_airframe                    an airframe profile, a .toml file or a shipped name (settings/airframe.py)
    run_one                          one closed-loop rollout -> (100 Hz trace, figures) (engine/simulation.py)
    make_spec, run_sweep             a sweep spec, and its chunked resumable run -> runs table (engine/)
    load_study, run_study            a study file, and its run with summary and report (study/)
    tune                             k_c and Q_W for a payload band from a sweep's runs (study/tune.py)
    export                           tuned.toml or values -> ArduPilot .param (vehicle/export.py)
    read_dataflash, read_mocap       the flight-log readers (flightdata/)
    identify, validate               an airframe from logs; model vs flight (flightdata/)
    main                             the command line (cli.py; each command is a stage's function in
                                     engine/, analysis/, study/, flightdata/ or vehicle/ commands.py)
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_API = {
    "SimParams": ("swingjax.sim.params", "SimParams"),
    "ParamError": ("swingjax.sim.params", "ParamError"),
    "compose": ("swingjax.settings", "compose"),
    "check": ("swingjax.settings", "check"),
    "Given": ("swingjax.settings", "Given"),
    "Composed": ("swingjax.settings", "Composed"),
    "SettingsError": ("swingjax.settings", "SettingsError"),
    "load_airframe": ("swingjax.settings.airframe", "load"),
    "run_one": ("swingjax.engine.simulation", "run_one"),
    "make_spec": ("swingjax.engine.spec", "make_spec"),
    "run_sweep": ("swingjax.engine.sweep", "run"),
    "load_study": ("swingjax.study.study", "load"),
    "run_study": ("swingjax.study.runner", "run"),
    "tune": ("swingjax.study.tune", "tune"),
    "export": ("swingjax.vehicle.export", "export"),
    "read_dataflash": ("swingjax.flightdata.dataflash", "read_dataflash"),
    "read_mocap": ("swingjax.flightdata.mocap", "read_mocap"),
    "identify": ("swingjax.flightdata.identify", "identify"),
    "validate": ("swingjax.flightdata.validate", "run"),
    "main": ("cli", "main"),
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    """The public API, imported on first use (module-level __getattr__, PEP 562)."""
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'swingjax' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list:
    return sorted(set(globals()) | set(_API))
