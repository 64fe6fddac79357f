"""numerics layer of mems_control."""
