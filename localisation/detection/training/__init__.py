"""Training the orange detector: network, data, loss and loop; export and quantisation to ONNX."""
