"""Export of trained policies for deployment.

Modules:
  onnx      `export_onnx(checkpoint, out)`: the deterministic mean action as an
            opset-17 ONNX graph (normalizer + actor MLP) with metadata

`onnx` / `onnxruntime` are optional (`pip install wbm[export]`) and imported
only when an export runs.
"""

# Names are imported on first use (PEP 562): `import wbm.export` pulls in neither jax nor onnx.
_EXPORTS = {
    "ExportError": "onnx",
    "build_model": "onnx",
    "compare_with_jax": "onnx",
    "export_onnx": "onnx",
    "resolve_source": "onnx",
}


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'wbm.export' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"wbm.export.{module}"), name)
    globals()[name] = value
    return value


__all__ = sorted(_EXPORTS)
