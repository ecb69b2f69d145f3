"""Figure pieces behind `jaxstrain.plot` (matplotlib, Agg): shared helpers and the sphere domain."""
