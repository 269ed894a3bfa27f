"""The service: settings, the runtime that owns the cell's loops, the REST API, the store, harvest
and training jobs."""
