"""Agents for the suction_gym tasks: the paper's QP agent, baselines, RL."""
