"""tripod_bringup: Launcher, MCAP recorder and player, offline analysis and plots for the tripod
stack."""
