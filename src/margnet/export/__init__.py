"""Export: the network and the onboard chain to C99 and ONNX, with verification."""
