"""vitacbullet: visuo-tactile simulation, Tactile Motion Correlation and policies on CPU."""
__version__ = "0.1.0"
