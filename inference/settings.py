"""``--set NAME=VALUE`` options: parameters to fix and constants to change.

One parser for every command (``fit``, ``check``, ``gap``, ``simulate``):
a malformed option, an unknown name, a name given twice or a value that is
not a finite number is a one-line :class:`~.errors.UsageError`.
"""

import math

from janssen.models.constants import PAPER

from .errors import UsageError

__all__ = ["CONSTANTS", "RECORD_SETUP", "split_settings", "resolve_products"]

#: Names of the constants that ``--set`` may change (fields of ``Constants``).
CONSTANTS = tuple(PAPER.as_dict())
#: Set-up values of a force record that ``fit`` and ``check`` take from ``--set``
#: when the record lacks the column: its drive velocity [µm/s] (a raw record is
#: often just time and force; ``janssen events`` takes it as ``--velocity-um-s``).
RECORD_SETUP = ("velocity_um_s",)


def split_settings(settings, parameters, *, setup=()) -> tuple[dict, dict]:
    """Split ``--set`` options into parameter values and constant values.

    Parameters
    ----------
    settings : list of str
        ``NAME=VALUE`` texts.
    parameters : iterable of str
        Parameter names the command accepts.
    setup : iterable of str
        Record set-up names the command accepts too (:data:`RECORD_SETUP`),
        returned with the constants.

    Returns
    -------
    params, constant_values : dict
        Name → float, for parameters and for constants (:data:`CONSTANTS`)
        and set-up values.
    """
    parameters, setup = tuple(parameters), tuple(setup)
    params, constant_values = {}, {}
    for item in settings or []:
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name:
            raise UsageError(f"--set {item!r}: expected NAME=VALUE")
        if name in parameters:
            target = params
        elif name in CONSTANTS or name in setup:
            target = constant_values
        else:
            also = f"; a record's set-up: {', '.join(setup)}" if setup else ""
            raise UsageError(f"--set {name}: unknown name; parameters: {', '.join(parameters)}; "
                             f"constants: {', '.join(CONSTANTS)}{also}")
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


def resolve_products(params, products) -> dict:
    """Replace each product ``K × parameter`` in ``params`` by the parameter.

    ``--set p=0.14`` means K·µd_ref = 0.14 in every command; where a command
    needs the parameter itself (``simulate``), it is ``p / K``, so K must be
    given too. A product and its parameter both given is an error.

    Parameters
    ----------
    params : dict
        Name → value, from :func:`split_settings`.
    products : dict
        Product name → parameter name (``{"p": "mu_d_ref", ...}``).
    """
    out = {k: v for k, v in params.items() if k not in products}
    for product, name in products.items():
        if product not in params:
            continue
        if name in params:
            raise UsageError(f"--set {name} and --set {product} (= K·{name}): give one")
        if "K" not in params:
            raise UsageError(f"--set {product} (= K·{name}) needs --set K=... to give {name}")
        if params["K"] == 0:
            raise UsageError(f"--set {product} with K=0: {name} = {product}/K is undefined")
        out[name] = params[product] / params["K"]
    return out
