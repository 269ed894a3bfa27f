"""Perception and estimation: geometry, detection, surface points, localisers.

Imports neither ``robot`` nor ``app`` (DESIGN.md: ``app → robot → localisation``).
"""
