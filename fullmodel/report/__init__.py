"""Moved: the validation report is ``comparison.report`` (it compares both models, so it
lives in the package that depends on both).  ``python -m fullmodel.report ...`` still
works: it prints a deprecation message and forwards to ``python -m comparison.report``."""
