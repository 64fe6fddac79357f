"""ros layer of mems_control."""
