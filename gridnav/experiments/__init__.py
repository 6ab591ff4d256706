"""Experiments: training and scoring, the paper's tables, its exploratory analysis and the
grid-vs-physics fidelity study. They sit above the core, :mod:`physics` and :mod:`viz`, and
below :mod:`gridnav.app` (docs/design.md)."""
