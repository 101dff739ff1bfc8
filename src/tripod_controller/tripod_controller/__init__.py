"""tripod_controller: Reference trajectory, constrained inverse dynamics and the DHSMC, ISMC and ID
control laws."""
