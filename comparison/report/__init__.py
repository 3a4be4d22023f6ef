"""The validation report: the same chute with both models, side by side.

    mpirun -n 2 python -m comparison.report run --output OUT [--config coarse|full|FILE.toml]
    python -m comparison.report render --output OUT  # figures + report.md from OUT's data

``config`` (what is computed, ``ReportConfig``), ``compute`` (one function per section,
MPI), ``render`` (checks the results folder, draws, writes ``report.md``/``report.json``).
"""
