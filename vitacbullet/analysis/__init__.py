"""TMC analysis helpers: synthetic marker images with known motion, a small numpy classifier,
and the paper's Fig. 2 experiment (``vitacbullet tmc-analysis``)."""
