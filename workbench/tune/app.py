"""Entry of the Streamlit workbench app (``semanticflow tune`` runs this file).

Two pages: Tune (this package's :mod:`.tune_page`) and Review (:mod:`.review_page`, the
label review). A missing review page is left out, so the app runs without it.
"""

from __future__ import annotations

import importlib
import importlib.util

import streamlit as st

from workbench.tune import tune_page


def _review_render():
    """The Review page's ``render``, or None while that module does not exist."""
    if importlib.util.find_spec("workbench.tune.review_page") is None:
        return None
    # An error inside the page is raised, not hidden: Streamlit shows its traceback.
    return importlib.import_module("workbench.tune.review_page").render


def main() -> None:
    st.set_page_config(page_title="SemanticFlow workbench", layout="wide")
    pages = [st.Page(tune_page.render, title="Tune", url_path="tune", default=True)]
    review = _review_render()
    if review is not None:
        pages.append(st.Page(review, title="Review", url_path="review"))
    st.navigation(pages).run()


main()
