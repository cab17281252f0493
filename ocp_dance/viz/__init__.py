"""Figures (matplotlib, headless) and, later, the Meshcat viewer. Never imported by solvers."""
