#!/usr/bin/env bash
# Regenerate every SIMULATED dataset in data/ from its design in data/designs/.
#
#   bash data/make_data.sh              # rewrites data/*.csv (from any directory)
#   OUT=/tmp/x bash data/make_data.sh   # writes the files to /tmp/x instead
#   JANSSEN=/path/to/janssen bash data/make_data.sh
#
# One `janssen simulate` command per file, each with its own seed; the output
# is deterministic (tests/test_simulate.py checks it reproduces the bundled
# files byte for byte). Parameter values and where they come from:
# data/README.md.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-data}
if [[ -z "${JANSSEN:-}" ]]; then
    if [[ -x .venv/bin/janssen ]]; then JANSSEN=.venv/bin/janssen; else JANSSEN=janssen; fi
fi
D=data/designs

# (a) Fig. 1b: force against height, both directions, 16 µm/s, RH 42 %.
"$JANSSEN" simulate column --design $D/column_height_16um.csv \
    --set K=1.08 --set mu_d_ref=0.11023 --set b=0.012 --set c_rh=0.002663 \
    --noise 0.005 --seed 1 -o "$OUT/column_height_16um.csv"

# (b) Fig. 2a: steady force against velocity at H = 77 mm, RH 42, 53, 62, 72 %.
"$JANSSEN" simulate column --design $D/column_velocity_rh.csv \
    --set K=1.08 --set mu_d_ref=0.11023 --set b=0.012 --set c_rh=0.002663 \
    --noise 0.005 --seed 2 -o "$OUT/column_velocity_rh.csv"

# (b') Fig. 2a, dry (RH 2 %): own level and the dry column b, no humidity slope.
"$JANSSEN" simulate column --design $D/column_velocity_dry.csv \
    --set K=1.08 --set mu_d_ref=0.11143 --set b=0.011 --set c_rh=0 \
    --noise 0.005 --seed 3 -o "$OUT/column_velocity_dry.csv"

# (c) Slider: friction coefficient against velocity, RH 40 % and dry.
"$JANSSEN" simulate slider --design $D/slider_rh40.csv \
    --set mu_ref_slider=0.09216 --set b_slider=0.027 --set c_rh_slider=0 \
    --noise 0.03 --seed 4 -o "$OUT/slider_rh40.csv"
"$JANSSEN" simulate slider --design $D/slider_dry.csv \
    --set mu_ref_slider=0.09578 --set b_slider=0.024 --set c_rh_slider=0 \
    --noise 0.03 --seed 5 -o "$OUT/slider_dry.csv"

# (d) Fig. 3: stick-slip F_max and F_min against velocity, H = 77 mm, RH 45 %; F_min a
#     constant level (the paper's "no noticeable variation") observed with 0.03 N noise.
"$JANSSEN" simulate stickslip --design $D/stickslip.csv \
    --set K=1.08 --set mu_s0=0.125 --set beta_s=0.018 \
    --set f_min=6.92 --set f_min_slope=0 --set sigma_f_min=0.03 \
    --noise 0.01 --seed 6 -o "$OUT/stickslip.csv"

# (d') Stick-slip at RH 30, 45 and 60 %: aging that grows with humidity,
#      βs(RH) = 0.016 + 0.0004·(RH − 40) (0.012 to 0.024; an assumption, see data/README.md).
"$JANSSEN" simulate stickslip --design $D/stickslip_humidity.csv \
    --set K=1.08 --set mu_s0=0.125 --set beta_s=0.016 --set c_rh_beta_s=0.0004 \
    --set c_rh_s=0 --set f_min=6.92 --set f_min_slope=0 --set sigma_f_min=0.03 \
    --noise 0.01 --seed 10 -o "$OUT/stickslip_humidity.csv"

# (d'') Stick-slip rows, rows within 1-3 % of the transition V_c = 4.39 µm/s on both
#       sides and steady rows: the file that spans the transition.
"$JANSSEN" simulate stickslip --design $D/stickslip_transition.csv \
    --set K=1.08 --set mu_s0=0.125 --set beta_s=0.018 \
    --set f_min=6.92 --set f_min_slope=0 --set sigma_f_min=0.03 \
    --noise 0.01 --seed 11 -o "$OUT/stickslip_transition.csv"

# (e) Tripod on a tilted duralumin plate: sliding angles, µs = 0.170.
"$JANSSEN" simulate static --design $D/tripod.csv \
    --set mu_s_static=0.17 \
    --noise 0.03 --seed 7 -o "$OUT/tripod.csv"

# (f) Static Janssen measurement (piston moved down, ε = −1): K·µs.
"$JANSSEN" simulate static --design $D/static_janssen.csv \
    --set K=1.08 --set mu_s_static=0.17 \
    --noise 0.005 --seed 8 -o "$OUT/static_janssen.csv"

# (g) A paper-on-paper slider on a spring (k = 168 N/m, F_N = 0.3 N; Heslot et al. 1994's
#     kind of set-up, the real record's spring): F_max against velocity, 1 µm/s to 3 mm/s.
"$JANSSEN" simulate slider_stickslip --design $D/slider_stickslip.csv \
    --set mu_s0_slider=0.40 --set beta_s_slider=0.03 \
    --noise 0.01 --seed 9 -o "$OUT/slider_stickslip.csv"

# (h) A wall normal-stress sensor (DESIGN.md §7) in the column of (a): H = 77 mm, sensors
#     10, 30, 50 and 70 mm above the piston, pushed up at 0.1, 1, 10, 16 and 100 µm/s,
#     RH 42 %; the column's own law (K = 1.08, as (a)), 2 % sensor noise.
"$JANSSEN" simulate wall_stress --design $D/wall_stress.csv \
    --set K=1.08 --set mu_d_ref=0.11023 --set b=0.012 --set c_rh=0.002663 \
    --noise 0.02 --seed 12 -o "$OUT/wall_stress.csv"
