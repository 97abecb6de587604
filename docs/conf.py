"""Sphinx configuration of the janssen documentation (``make docs``).

The pages are Markdown (MyST); the notebooks are rendered from executed copies
(myst-nb, no execution by Sphinx itself); three kinds of page are generated
from the code at every build by the local extension ``_ext/janssen_pages.py``
(the file formats from the reader's rule table, the command line from its
argparse parser, the notebooks' executed copies), so that they cannot drift
from what the code does. Everything builds offline: no intersphinx, and MathJax
is served from the site itself (sphinx-mathjax-offline).
"""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

project = "janssen"
author = "the janssen developers"
copyright = "2026, the janssen developers"

extensions = [
    "myst_nb",                 # Markdown pages and rendered notebooks (includes myst_parser)
    "sphinx.ext.autodoc",      # the API reference, from the docstrings
    "sphinx.ext.napoleon",     # numpydoc-style docstrings
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # MathJax copied into the site: equations render offline
    "janssen_pages",           # generated pages (formats, command line, notebooks)
]

source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "_generated/*.md", "README.md", "**/.ipynb_checkpoints"]
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# The notebooks are executed by the test suite (tests/notebooks/) or by the
# extension when no current executed copy exists, never by myst-nb.
nb_execution_mode = "off"
nb_merge_streams = True

autodoc_member_order = "bysource"
autodoc_typehints = "none"      # the numpydoc sections say the types, with units
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False

html_theme = "furo"
html_title = "janssen"
html_static_path = []
html_show_sourcelink = False

# Every cross-reference to a janssen object must resolve (-W makes a broken one fail the
# build). References by short or relative name inside the library's docstrings (to
# modules this site does not document) and the types numpydoc names (array_like,
# optional, pandas.DataFrame: no intersphinx, the build is offline) are not checked.
nitpicky = True
nitpick_ignore_regex = [(r"py:.*", r"(?!janssen\.).*")]
