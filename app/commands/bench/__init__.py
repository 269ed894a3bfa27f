"""``pickpoint bench NAME``: benchmarks that report medians, with the machine stated.

Speed targets are measured here, not in timed unit tests (the machines are shared and noisy).
"""

from app.commands.bench.command import register

__all__ = ["register"]
