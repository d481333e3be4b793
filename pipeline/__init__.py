"""EchoTrack pipeline: detect, track and predict pedestrians in ultrasonic range-azimuth images."""

__version__ = "0.1.0"
