"""tripod_sim: MuJoCo plant of the tripod with seeded sensor noise and the paper's disturbance
schedule."""
