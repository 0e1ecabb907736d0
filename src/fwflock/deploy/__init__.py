"""Deployment: the actor exported to ONNX, and run on ONNX Runtime behind the PyTorch interface."""

from fwflock.deploy.onnx import OnnxActor, export_onnx, parity

__all__ = ["OnnxActor", "export_onnx", "parity"]
