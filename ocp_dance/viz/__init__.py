"""Figures (matplotlib, headless) and the Meshcat viewer (:mod:`.view`). Never imported by solvers."""
