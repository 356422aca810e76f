"""Virtual repair cell: synthetic damaged parts, rendered camera, ToF sensor, positioner."""
