"""The edges: CLI, batch simulator, process launcher, analysis."""
