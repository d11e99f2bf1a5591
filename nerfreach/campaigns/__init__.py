"""Evaluation campaigns: many runs of the navigation diagram on Ray, resumable, summarised.

Usage::

    from nerfreach.campaigns import evaluate, load_campaign

    campaign, runs = load_campaign("nerfreach/campaigns/quick.yaml")   # or "paper", "quick"
    report = evaluate("quick", "results", workers=2)                    # Ray embedded here
    report = evaluate("paper", "results", address="auto")               # on a running cluster

or ``nerfreach evaluate CAMPAIGN.yaml --out DIR [--workers N] [--address ADDR] [--record]``.
Modules: ``schema`` (the typed campaign file and its runs), ``variants`` (the planner
variants), ``runner`` (one run on a worker), ``engine`` (Ray), ``results`` (rows and
results.csv), ``summary`` (summary.md), ``figures``. The engine imports Ray only when a
campaign runs.
"""

from nerfreach.campaigns.engine import EvaluationReport, evaluate
from nerfreach.campaigns.schema import VARIANTS, Campaign, RunSpec, campaign_path, load_campaign

__all__ = [
    "VARIANTS",
    "Campaign",
    "EvaluationReport",
    "RunSpec",
    "campaign_path",
    "evaluate",
    "load_campaign",
]
