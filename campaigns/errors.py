"""Exceptions of the campaign layer; every one derives from `CampaignError`."""

from __future__ import annotations


class CampaignError(Exception):
    """Base of every error raised by ``campaigns``."""


class CampaignSpecError(CampaignError, ValueError):
    """A campaign file or dictionary is invalid (unknown key, value out of range, bad sweep)."""


class RunFailedError(CampaignError, RuntimeError):
    """One run of a campaign failed (an FMU error, a diverging run, a crashed worker)."""


class ResultsStoreError(CampaignError, OSError):
    """The results folder cannot be read or written, or belongs to another campaign."""
