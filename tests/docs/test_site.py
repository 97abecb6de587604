"""The built documentation site holds every subcommand, every option and every public
API name (docs/_ext/janssen_pages.py: the same check fails ``make docs`` itself).

The site is built by ``make docs``, after the test suite in ``.ci/run``, which then runs
this file on it; in a plain ``make test`` without a built site the check of the site is
skipped, while the checker itself is tested on made-up pages.
"""

import importlib.util

import pytest
from helpers.paths import REPO

SITE = REPO / "docs" / "_build" / "html"


def _pages():
    spec = importlib.util.spec_from_file_location("janssen_pages",
                                                  REPO / "docs" / "_ext" / "janssen_pages.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_required_names_cover_every_subcommand_option_and_api_name():
    import janssen
    from janssen.inference.commands import COMMANDS

    required = _pages().required_names()
    assert {f"janssen {name}" for name in COMMANDS} <= set(required["cli.html"])
    for option in ("--draws", "--at", "--design", "--stiffness-N-m", "--sims", "--quick",
                   "-o"):
        assert option in required["cli.html"], option
    assert sorted(required["api.html"]) == sorted(
        f"janssen.{name}" for name in janssen.__all__ if name != "__version__")


def test_the_checker_finds_what_a_page_lacks(tmp_path):
    (tmp_path / "cli.html").write_text("<p><code>janssen fit</code> --draws</p>")
    required = {"cli.html": ["janssen fit", "--draws", "--seed"], "api.html": ["janssen.fit"]}
    assert _pages().site_omissions(tmp_path, required) == [("cli.html", "--seed"),
                                                           ("api.html", "janssen.fit")]


@pytest.mark.skipif(not (SITE / "index.html").is_file(),
                    reason="no built site (make docs builds it; .ci/run checks it after)")
def test_every_subcommand_option_and_api_name_is_on_the_built_site():
    missing = _pages().site_omissions(SITE)
    assert not missing, f"missing from the built site: {missing}"
