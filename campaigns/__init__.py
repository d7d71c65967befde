"""Batch disturbance-robustness campaigns.

Public API: `CampaignSpec` (campaign files, ``docs/campaigns.md``), `run_campaign`, `ResultsStore`
(a local folder or an fsspec URL), `run_limit` (campaigns above 100,000 runs), and the parameter
registry `PARAMETERS`.
"""

from campaigns.errors import CampaignError, CampaignSpecError
from campaigns.parameters import PARAMETERS
from campaigns.runner import CampaignResult, run_campaign
from campaigns.spec import CampaignSpec, run_limit
from campaigns.store import ResultsStore

__all__ = ["CampaignError", "CampaignResult", "CampaignSpec", "CampaignSpecError", "PARAMETERS", "ResultsStore",
           "run_campaign", "run_limit"]
