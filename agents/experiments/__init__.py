"""Experiments that build agents: the paper's suite and figures, the RL study, their command lines.

- :mod:`agents.experiments.paper`: the paper's scenario lists (Sec. 7.4), the baseline
  suite, the paper's numbers beside ours, ``run_paper_suite``;
- :mod:`agents.experiments.figures`: the paper's figures from a suite's episodes;
- :mod:`agents.experiments.rl_study`: residual SAC variants and SAC from scratch against the base agent;
- :mod:`agents.experiments.cli`: the command lines (``suction-gym-evaluate``, ``-train``,
  ``-study-rl``, ``-twin``), also run as ``python scripts/<name>.py``.

The episode runner, summaries and tables they use are :mod:`suction_gym.evaluation`.
"""
