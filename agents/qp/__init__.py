"""The paper's QP agent: cup model, estimator and controller."""
