"""trackrl: Deep Sensorimotor Control by Imitating Predictive Models of Human Motion."""

__version__ = "0.1.0"
