"""Every markdown and figure writer of the studies, each drawn from a study's saved results
(results.json, summary.json, the .npz paths) alone, so a report can be rewritten without rerunning:
``reproduce`` (report.md, tables.md), ``seeds`` (summary.md), ``compare``, ``regimes``, ``models``
(the table of ``pe-mujoco models``), ``figures`` (Fig. 5-10), and ``format``, the one copy of the
number formatters they share. ``q_ablations.json`` is package data (the measured Q ablations that
report.md cites). Reports compute no results and never import ``studies``: they import
``study.metrics``, ``study.runs`` and ``study.pipeline`` (plus core, control, learn, envs)."""
