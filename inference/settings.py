"""``--set NAME=VALUE`` options: parameters to fix and constants to change.

One parser for every command (``fit``, ``check``, ``gap``, ``simulate``):
a malformed option, an unknown name, a name given twice or a value that is
not a finite number is a one-line :class:`~.errors.UsageError`.
"""

import math

from janssen.models.constants import PAPER

from .errors import UsageError

__all__ = ["CONSTANTS", "split_settings"]

#: Names of the constants that ``--set`` may change (fields of ``Constants``).
CONSTANTS = tuple(PAPER.as_dict())


def split_settings(settings, parameters) -> tuple[dict, dict]:
    """Split ``--set`` options into parameter values and constant values.

    Parameters
    ----------
    settings : list of str
        ``NAME=VALUE`` texts.
    parameters : iterable of str
        Parameter names the command accepts.

    Returns
    -------
    params, constant_values : dict
        Name → float, for parameters and for constants (:data:`CONSTANTS`).
    """
    parameters = tuple(parameters)
    params, constant_values = {}, {}
    for item in settings or []:
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name:
            raise UsageError(f"--set {item!r}: expected NAME=VALUE")
        if name in parameters:
            target = params
        elif name in CONSTANTS:
            target = constant_values
        else:
            raise UsageError(f"--set {name}: unknown name; parameters: {', '.join(parameters)}; "
                             f"constants: {', '.join(CONSTANTS)}")
        if name in target:
            raise UsageError(f"--set {name} given twice")
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f"--set {name}={text!r}: not a number") from None
        if not math.isfinite(value):
            raise UsageError(f"--set {name}={text!r}: not a finite number")
        target[name] = value
    return params, constant_values
