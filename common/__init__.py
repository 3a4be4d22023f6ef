"""What both models share, and nothing of either: the ground floor of the repository.

- ``common.records``: typed parameter records (``Record``, ``param``), TOML loading and
  ``ConfigError``;
- ``common.logs``: rank-aware logging (``get_logger``);
- ``common.serialize``: JSON that is always valid (NaN and infinities written as null) and
  HDF5 attributes from flat records;
- ``common.cli``: the command-line conventions (the output folder is ``--output``);
- ``common.ansatz``: the closed forms of the thin-layer ansatz ρ = 1 - A sin(πz/2h) that
  both models use (μ, α1 and its traction-free shift, the amplitude cubic and its rate).

``thinlayer``, ``geometry`` and ``fullmodel`` import from here; this package imports
none of them.  (Named ``common`` for what it is — the part held in common — rather than
after either model.)
"""
