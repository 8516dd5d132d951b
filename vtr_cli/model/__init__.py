"""The domain types that storage, the log readers, vision, control and the simulator share."""
