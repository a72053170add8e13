"""Datasets: snapshot episodes from demos and simulated recordings, the build job, LeRobot export."""
