"""Stage 1: defect detection on metal surface images (ONNX YOLO models)."""
