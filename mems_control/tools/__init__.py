"""tools layer of mems_control."""
