"""loop layer of mems_control."""
