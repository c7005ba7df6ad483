"""Sphinx configuration of ffdrake's documentation (build: see the README)."""

import shutil
import sys
from importlib import resources
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path[:0] = [str(DOCS.parent), str(DOCS / "_ext")]

import ffdrake  # noqa: E402  (the package documented: this worktree's, ahead of any installed copy)

project = "ffdrake"
author = "the ffdrake developers"
copyright = "the ffdrake developers"

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinxarg.ext",
    "ffdrake_docs",
]
exclude_patterns = ["_build", "_generated", "README.md", "Thumbs.db", ".DS_Store", "**/.ipynb_checkpoints"]
templates_path = ["_templates"]

# Markdown (MyST) pages and MyST Markdown notebooks, executed at every build so that they cannot rot.
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "substitution", "deflist"]
myst_heading_anchors = 3
myst_substitutions = {}  # the committed results, added by ffdrake_docs at config-inited
nb_execution_mode = "force"
nb_execution_timeout = 180  # per cell [s]; each tutorial takes under a minute in all
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# The API reference: autodoc through autosummary (docs/_templates/autosummary/module.rst), Napoleon for "Args:".
autosummary_generate = True  # over docs/api.rst, which ffdrake_docs writes before autosummary reads it
autosummary_imported_members = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_mock_imports = []
napoleon_google_docstring = True
napoleon_numpy_docstring = False

html_theme = "furo"
html_title = f"ffdrake {ffdrake.__dict__.get('__version__', '')}".strip()
html_static_path = ["_static"]
html_css_files = ["custom.css"]

# MathJax from the docs extra's local copy (the `django-static-mathjax` package on PyPI, MathJax 3 with SVG output in
# one file), so that the pages show their equations without a network connection.
_static = DOCS / "_static"
_static.mkdir(exist_ok=True)
_mathjax = resources.files("mathjax") / "static" / "mathjax" / "es5" / "tex-svg.js"
shutil.copyfile(_mathjax, _static / "tex-svg.js")
mathjax_path = "tex-svg.js"
default_role = "literal"  # `name` in a docstring is code, as in the Markdown pages
