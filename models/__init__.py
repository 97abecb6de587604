"""Forward physics of the confined granular column and its probabilistic scenes.

The physics functions run on NumPy arrays and PyTensor tensors alike.
"""

# determinism: imported for its effect, PyTensor without fastmath (bit-identical results
# in every process, cold or warm compile cache); before any graph is compiled.
from . import determinism  # noqa: F401
from .constants import PAPER, Constants
from .friction import aging_exponent, mu_dynamic, mu_from_tilt, mu_static_aged
from .janssen import (
    hydrostatic_weight,
    invert_janssen,
    janssen_argument,
    janssen_force,
    log_janssen_force,
    saturation_force,
)
from .special import dlog_exprel, exprel, log_exprel, log_exprel_prime
from .stick import (
    HORIZON_S,
    Regime,
    StickSolution,
    continued_stick_time,
    slider_log_jacobian,
    slider_log_strength,
    slider_peak_gap,
    slider_stick_gap,
    slider_strength,
    solve_peak_gap,
    solve_slider_stick_time,
    solve_stick_time,
    stick_gap,
    strength,
)

_TENSOR_FUNCTIONS = ("stick_time_tensor", "peak_gap_tensor", "slider_stick_time_tensor",
                     "continued_stick_time_tensor", "slider_continued_stick_time_tensor",
                     "peak_tensor")


def __getattr__(name):
    if name in _TENSOR_FUNCTIONS:
        # The Ops' module imports pytensor (+0.2–0.6 s over NumPy, `python -c "import
        # pytensor.tensor"`), which NumPy-only use of janssen.models need not pay.
        from . import stick_ops

        return getattr(stick_ops, name)
    if name == "__version__":
        # janssen.__version__ (the installed distribution's), read on access
        import janssen

        return janssen.__version__
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "PAPER", "Constants",
    "aging_exponent", "mu_dynamic", "mu_from_tilt", "mu_static_aged",
    "hydrostatic_weight", "invert_janssen", "janssen_argument", "janssen_force",
    "log_janssen_force", "saturation_force",
    "dlog_exprel", "exprel", "log_exprel", "log_exprel_prime",
    "HORIZON_S", "Regime", "StickSolution", "solve_stick_time", "solve_peak_gap",
    "peak_gap_tensor", "stick_gap",
    "stick_time_tensor", "strength",
    "slider_strength", "slider_log_strength", "slider_log_jacobian", "slider_stick_gap",
    "solve_slider_stick_time", "slider_peak_gap",
    "continued_stick_time", "slider_stick_time_tensor", "continued_stick_time_tensor",
    "slider_continued_stick_time_tensor", "peak_tensor",
]
