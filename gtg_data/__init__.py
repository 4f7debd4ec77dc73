"""gtg-data: GraspNet-1Billion scenes to relabelled, sharded training graphs for Grasp the Graph 2.0."""

__version__ = "0.1.0"
