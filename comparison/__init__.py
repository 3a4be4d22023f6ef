"""The two models side by side: the full (layer-resolved) model judged against the
thin-layer theory.  Depends on both ``fullmodel`` and ``thinlayer`` (neither depends on it).

- ``comparison.parameters``: the thin-layer parameters of a full-model operating point;
- ``comparison.growth``: growth of small perturbations in the 3D model against the
  reduced dispersion relation (transverse and spatial);
- ``comparison.validation``: the tables of the validation (μ convergence, α table,
  flat-layer column sweep);
- ``comparison.report``: the validation report (``python -m comparison.report``).
"""
