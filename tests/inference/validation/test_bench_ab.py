"""The two-tree speed comparison (inference/validation/bench_ab.py): its table's figures.

The runs themselves are subprocesses of minutes (``python -m
janssen.inference.validation.bench_ab BEFORE AFTER``); here the table is built
from made-up runs whose minima, medians and paired differences are known, and
the command line refuses an unknown row. Well under a second.
"""

import pytest
from janssen.inference.validation.bench_ab import AB_ROWS, format_ab, main


def _run(wall, cpu, load=1.0, returncode=0):
    return {"wall_s": wall, "cpu_s": cpu, "load": load, "returncode": returncode, "error": []}


def test_the_table_gives_minima_medians_and_paired_differences():
    result = {"fit": {"before": [_run(3.0, 2.0), _run(2.0, 1.5), _run(4.0, 2.5)],
                      "after": [_run(2.5, 1.0, 3.5), _run(1.0, 1.0), _run(3.0, 2.0)]}}
    text = format_ab(result)
    before, after, pairs = text.splitlines()[1:4]
    assert before.split()[:6] == ["fit", "before", "2.00s", "3.00s", "1.50s", "2.00s"], before
    assert after.split()[:6] == ["fit", "after", "1.00s", "2.50s", "1.00s", "1.00s"], after
    # paired wall differences −0.5, −1.0, −1.0: median −1.00; CPU −1.0, −0.5, −0.5
    assert "wall -1.00 s (-1.00 … -0.50)" in pairs, pairs
    assert "CPU -0.50 s (-1.00 … -0.50)" in pairs, pairs
    assert "load 1.0–3.5" in pairs, pairs


def test_a_failed_run_is_left_out_of_the_figures_and_the_pairs():
    result = {"gap": {"before": [_run(10.0, 9.0), _run(99.0, 99.0, returncode=1)],
                      "after": [_run(8.0, 7.0), _run(9.0, 8.0)]}}
    text = format_ab(result)
    assert "median of 1 pairs: wall -2.00 s" in text, text
    assert "99" not in text, text


def test_an_unknown_row_is_refused():
    assert "fit_stickslip" in AB_ROWS
    with pytest.raises(SystemExit) as exit_info:
        main(["a", "b", "--rows", "fit,nonsense"])
    assert exit_info.value.code == 2
