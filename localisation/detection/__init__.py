"""Finding fruit in images: the ONNX and colour detectors, their metrics, and the detector's
training."""
