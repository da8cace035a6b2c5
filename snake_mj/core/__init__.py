"""Layer 0, core: what every other layer builds on and that imports nothing of snake_mj above
it: configuration (``config``, ``params``), the controller-plant interface (``interface``),
the joint map, the simplified model's algebra, chain geometry, the palette, data paths and
the safe output directory."""
