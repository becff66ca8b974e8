"""Telemetry: metrics.jsonl, the Rerun recording and dashboard, media, curves, the status line, role logs."""
