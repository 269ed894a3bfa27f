"""Learned localisers served with onnxruntime: the graphs, tree ensembles and building blocks."""
