"""The service: settings, CLI, API, loops, 3D scene, recorder and store."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pickpoint")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
