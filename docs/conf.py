"""Sphinx configuration of the switch-casadi documentation.

Build: ``python -m sphinx -W --keep-going -b html docs docs/_build/html`` (README: Documentation).
The notebooks are rendered from their stored outputs (tests/test_notebooks.py executes them).
"""

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

project = "switch-casadi"
author = "switch-casadi developers"
copyright = "2026, switch-casadi developers"

extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.mathjax", "safe_docstrings", "cli_reference"]

exclude_patterns = ["_build", "**.ipynb_checkpoints", "figures"]
myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]   # a page may start its sections at any level
nb_execution_mode = "off"            # stored outputs; tests/test_notebooks.py runs the notebooks
nb_merge_streams = True

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}

html_theme = "furo"
html_title = "switch-casadi"
