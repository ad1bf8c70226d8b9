"""Errors of a study's report; each message says what is missing."""

from __future__ import annotations


class NotEnoughData(ValueError):
    """The study has no (or too few) submitted questionnaires to analyse."""
