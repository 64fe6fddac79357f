"""config layer of mems_control."""
