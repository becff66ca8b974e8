"""The run's metrics in a lab's trackers (TensorBoard, MLflow, W&B), forwarded from metrics.jsonl by one writer."""
