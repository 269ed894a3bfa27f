"""Helpers shared by the tests (never imported from a test module into another)."""
