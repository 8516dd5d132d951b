"""On-disk map, trial and ILC-memory formats (specified in docs/FORMAT.md)."""
