"""The co-simulation master, scenarios, analyses, campaigns and the command line."""
