"""Deployment: compose files, the router config, install checks and the network lab."""
