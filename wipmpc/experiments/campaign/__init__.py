"""Randomized robustness campaigns.

A campaign file (:mod:`.spec`), run i drawn from its seed (:mod:`.sampling`), runs executed on a
process pool or a Dask cluster (:mod:`.execute`), and the table of results (:mod:`.aggregate`).
"""

from wipmpc.experiments.campaign.aggregate import aggregate, deterministic_view, format_markdown, format_table
from wipmpc.experiments.campaign.execute import CampaignResult, execute_run, run_campaign
from wipmpc.experiments.campaign.sampling import RunSpec, reproduce_command, sample_run
from wipmpc.experiments.campaign.spec import Campaign, Distribution, fingerprint, load_campaign

__all__ = [
    "Campaign",
    "CampaignResult",
    "Distribution",
    "RunSpec",
    "aggregate",
    "deterministic_view",
    "execute_run",
    "fingerprint",
    "format_markdown",
    "format_table",
    "load_campaign",
    "reproduce_command",
    "run_campaign",
    "sample_run",
]
