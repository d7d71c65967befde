"""Batch disturbance-robustness campaigns.

Public API: `CampaignSpec` (campaign files, ``docs/campaigns.md``), `run_campaign`, `ResultsStore`,
and the parameter registry `PARAMETERS`.
"""

from campaigns.errors import CampaignError, CampaignSpecError
from campaigns.parameters import PARAMETERS
from campaigns.runner import CampaignResult, run_campaign
from campaigns.spec import CampaignSpec
from campaigns.store import ResultsStore

__all__ = ["CampaignError", "CampaignResult", "CampaignSpec", "CampaignSpecError", "PARAMETERS", "ResultsStore",
           "run_campaign"]
