"""Real flights in: DataFlash and MoCap readers, swing episodes, observer replay, model-vs-flight validation.

Nothing here imports JAX or MuJoCo at module level except the modules that simulate
(`replay`, `validate`); the readers and episode figures are numpy/pandas.
"""


class FlightDataError(ValueError):
    """A flight record cannot be used; the message names the file and what is missing or wrong."""
