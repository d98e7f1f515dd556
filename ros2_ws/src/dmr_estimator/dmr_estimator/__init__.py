"""Particle-filter velocity estimator (Algorithm 1) and the estimator node."""
