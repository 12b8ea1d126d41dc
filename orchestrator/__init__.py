"""The orchestrator: everything around the pure core, in rooms that import one way.

    cli            the `swarm` command line (Typer): parses, builds configs, prints
    experiments    published experiments: grids, claims, REPORT.md, figures
    analysis       run logs read back: measures, delivery, traces (sim == emulator), plots
    emulate        the process emulator's launcher: environment, robot fleet, live view
    sim            the vectorised batch simulator
    config, stats, provenance    the run configuration, statistics, versions

A package imports only those below it in this list (analysis and emulate are
siblings and never import each other); all may import the core packages
``environment`` and ``robot``. tests/unit/test_layout.py checks it.
"""
