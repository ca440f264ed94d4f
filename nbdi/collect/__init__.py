"""Data collection: scripted experts that write task-agnostic demonstration datasets."""
