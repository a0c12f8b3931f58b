"""The combined document that both the PDF (``report.py``) and the web page (``webpage.py``) render: its
templates, its front matter, and the cells both leave out. Its own module so that neither view imports the
other."""

from __future__ import annotations

from pathlib import Path

from .errors import UserFacingError

TEMPLATES = Path(__file__).resolve().parent / "templates"
BUILD_LOG_TAG = "build-log"
FRONT_LATEX = (r"Problem 1 (the proofs, then their numerical checks in brief), 2.1 the environment, 2.2 DDPG, "
               r"2.3 TD3, 3 the survey, and the collaboration and language-model statements; the appendix, from "
               r"page~\pageref{hw4-appendix} on, holds what the answers rest on.")


class ReportBuildError(UserFacingError):
    """The PDF cannot be built here (TeX missing, xelatex failed); the message says why."""


def cell_filters():
    """What the report leaves out, the PDF and the web page alike: cells tagged ``remove-cell``, inputs tagged
    ``hide-input`` and the outputs of ``build-log`` cells."""
    from nbconvert.preprocessors import TagRemovePreprocessor

    return TagRemovePreprocessor(remove_input_tags={"hide-input"}, remove_cell_tags={"remove-cell"},
                                 remove_all_outputs_tags={BUILD_LOG_TAG})
