"""Published experiments: the paper's grid, run in the simulator or the emulator, its claims,
results.csv, figures and REPORT.md. May import everything in orchestrator but the CLI.
"""
