"""What the two apps (quadrotor, robotarium_app) share: settings, output folders, the
report, progress, the command line. It knows nothing of either app."""
