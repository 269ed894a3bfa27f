"""Runs on the simulated cell that read its truth to measure: calibration, data collection, harvest
trials."""
