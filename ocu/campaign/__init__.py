"""``ocu campaign``: Monte-Carlo soaks on Ray.

One soak is one sample; a safety case needs the distribution. A campaign file
(:mod:`~ocu.campaign.spec`) names a mission, a number of runs and the ranges of the soak's
conditions; each run draws its own seed and conditions; :mod:`~ocu.campaign.engine` flies them
on Ray (embedded, or a cluster), each an isolated ``ocu soak`` process
(:mod:`~ocu.campaign.attempt`), retried once; :mod:`~ocu.campaign.report` aggregates the figures
(:mod:`~ocu.campaign.stats`), :mod:`~ocu.campaign.plots` draws them and
:mod:`~ocu.campaign.envelope` writes the corridor envelope they measured.
"""
