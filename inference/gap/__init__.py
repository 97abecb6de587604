"""``janssen gap``: does the column's weaker velocity strengthening come from K or from µ?

The slider measures the wall friction directly and strengthens by
b_slider ≈ 2.7·10⁻² per decade; the column, read through the Janssen force
with K held constant, by b_col ≈ 1.2·10⁻² (Ovarlez, Kolb & Clément; DESIGN.md
§1, §4). Three models are fitted to the same joint data (column + slider, and
the tripod / static Janssen data on K, when given), see
:data:`janssen.models.scenes.COLUMN_LAWS`:

==============  ============================================================
``shared``      K constant, the column's wall friction is the slider's law
                (one b, the slider's humidity slope), with its own level
``K_moves``     the column's wall friction is the slider's law (its b, the
                column's own level) and K(V) = K_dyn·(V/V_anchor)^κ, a power
                law (κ = d log10 K / d log10 V), K_dyn the flowing column's
                K at V_anchor, the geometric mean of the column's velocities
                (:func:`janssen.models.scenes.column_product`); V_ref does
                not enter it
``mu_differs``  K constant, the column has its own b_col
==============  ============================================================

What is reported, and how:

- ``delta_b = b_slider − b_col`` per posterior draw of ``mu_differs`` (the
  paper's definition: b_col with K held constant), and κ from ``K_moves``;
- PSIS-LOO of each model on the *joint* pointwise log-likelihood: the
  observed variables (``obs_column``, ``obs_slider``, ``obs_tripod``,
  ``obs_static_janssen``) are concatenated, in that sorted order, into one
  variable ``joint`` with one entry per measured row, so that leaving one
  out means leaving one measurement out, whatever its file
  (:func:`.loo.joint_log_likelihood`). Rows with a Pareto k above arviz's
  ``good_k`` are corrected by moment matching (Paananen et al. 2021,
  :func:`arviz.loo_moment_match`) with the model's own log density; the
  largest k before and after is reported. Stacking weights come from
  :func:`arviz.compare` (Yao et al. 2018);
- two models are told apart when their elpd differs by more than
  :data:`SEPARATION_SE` standard errors *of the difference* (pointwise, as
  :func:`arviz.compare` computes ``dse``) and by at least
  :data:`SEPARATION_MIN_ELPD` (below which arviz itself flags the
  difference as unreliable);
- prior sensitivity: the prior sd of K (with K_dyn) and of κ is multiplied
  by 3 and by 1/3 (:data:`DEFAULT_SENSITIVITY`), and K(V)'s anchor moved to
  the slowest and fastest column velocity; the models holding that
  parameter are reweighted to it (Pareto-smoothed importance weights, a
  refit where k̂ says so), and delta_b, κ, the comparison and the verdict
  are recomputed, each quantity's mean shift and sd ratio reported (a width
  that follows a prior's is called prior-driven); the static-K check is
  repeated with the tie 1 and 2 decades below the slowest column velocity.
  (arviz's power-scaling ``psense`` is not used: half of these models' prior
  is a ``pm.Potential`` on the products K·µ, which ``pm.compute_log_prior``
  does not see.)

The verdict separates two questions: *is there a gap* (delta_b's interval
excludes 0 and the shared model loses the comparison; read with the flowing
K equal to the static K, measured or, without a static Janssen file, the
paper's through K's prior), and *do the data say whether K or µ causes it*.
With one wall law, K(V) = p/µ_slider is checked against the static K at the
slowest column velocity; a failed check (label ``one wall law refuted``)
refutes one wall law *with* K continuous from rest to that velocity, and
leaves K or µ undecided. K and µ enter the column force only as the
product K·µ(V), so ``K_moves`` and ``mu_differs`` predict the column nearly
alike; the split comes from the slider and static data, from the priors, and
from two weak structural signals: the curvature of K_dyn·10^(κ d)·(µ + b d) over
many decades, and, when the column spans several RH, the fact that K(V)
multiplies the humidity term as well. When the two are within the
separation rule the verdict says "the data cannot separate these".

Modules, one concern each (imports run downwards, no cycle):

================  ==========================================================
``data``          the laws, the input files, :class:`GapResult`
``column``        the column's friction per posterior draw
``loo``           joint PSIS-LOO and moment matching
``compare``       elpd differences, the separation rule, the findings
``fits``          the fits of the three laws and what is computed from them
``wall``          one wall law: K(V) = p/µ_slider and the static-K check
``reference``     V_ref refused where a friction level meets its bound 0
``sensitivity``   prior scaling, reweighting or refits, the static tie moved
``verdict``       the verdict and the notes in words
``run``           :func:`run_gap`
``figures``       ``mu_velocity.png``, ``delta_b.png``
``report``        JSON, terminal report, CSV tables, the output folder
================  ==========================================================
"""

from .column import column_friction
from .compare import SEPARATION_MIN_ELPD, SEPARATION_SE, decide, distinct, elpd_difference
from .data import GAP_LAWS, STATIC_KINDS, GapResult, classify, load_in_order
from .loo import joint_log_likelihood, joint_loo
from .report import format_report, gap_json, write_gap_outputs
from .run import run_gap
from .sensitivity import DEFAULT_SENSITIVITY, scaled_prior

__all__ = [
    "GAP_LAWS",
    "STATIC_KINDS",
    "DEFAULT_SENSITIVITY",
    "SEPARATION_SE",
    "SEPARATION_MIN_ELPD",
    "GapResult",
    "classify",
    "load_in_order",
    "joint_log_likelihood",
    "joint_loo",
    "elpd_difference",
    "distinct",
    "decide",
    "scaled_prior",
    "column_friction",
    "run_gap",
    "gap_json",
    "format_report",
    "write_gap_outputs",
]
