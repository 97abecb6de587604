"""``--target one_wall_law``: the information a measurement carries about the gap's
static-K check, K(V_slowest) − K_static with K(V) = p(V)/µ_slider(V) (DESIGN.md §4, §7)."""

import pytest
from helpers.paths import REPO
from janssen.inference.errors import InputError

DATA = REPO / "data"
GAP_FILES = [DATA / n for n in ("column_velocity_rh.csv", "slider_rh40.csv", "tripod.csv",
                                "static_janssen.csv")]


def test_without_a_static_K_check_the_target_is_refused_before_fitting():
    from janssen.inference.design import run_design
    from janssen.inference.fitting import load_inputs

    with pytest.raises(InputError, match="no static-K check"):
        run_design(load_inputs(GAP_FILES[:2]), target="one_wall_law")


def test_a_slider_at_the_slowest_column_velocity_informs_the_check_most():
    """K(V_slowest) = p/µ_slider at the column's slowest velocity (10 µm/s): slider rows
    there narrow µ_slider(10 µm/s) more than the same rows at 5 nm/s, four decades away
    (a linear law's prediction at x₀ is narrowed most by data at x₀), so their EIG about
    the check's difference is larger, by more than twice the combined Monte Carlo error.
    And today's difference is the one janssen gap's check reports (the same draws)."""
    import janssen

    menu = [{"scene": "slider", "velocity_um_s": v, "rh_pct": 40.0, "repeats": 20}
            for v in (10.0, 0.005)]
    result = janssen.design(GAP_FILES, target="one_wall_law", menu=menu, draws=300, seed=1,
                            outer=200)
    near, far = result.candidates
    gap = near["eig"] - far["eig"]
    se = (near["eig_se"] ** 2 + far["eig_se"] ** 2) ** 0.5
    assert gap > 2 * se, (f"slider rows at 10 µm/s: EIG {near['eig']:.4f} ± {near['eig_se']:.4f}"
                          f"; at 5 nm/s {far['eig']:.4f} ± {far['eig_se']:.4f}: the near ones "
                          f"lead by {gap:.4f}, under 2 se ({2 * se:.4f})")
    check = result.extra["one_wall_law"]
    assert check["K_slowest"]["velocity_um_s"] == 10.0
    # the same draws: the sds differ only by the n vs n − 1 of 600 draws (8e-4 relative)
    assert abs(near["sd_now"] / check["difference"]["sd"] - 1) < 2e-3, (
        near["sd_now"], check["difference"])
