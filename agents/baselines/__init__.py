"""Baselines for the paper's comparisons (Sec. 7.4): the open-loop planner and the point finger's mechanics."""
