"""The network lab: hddpg's real services in separate network namespaces on this
machine, joined through a router by shaped, lossy links that can be cut — what loopback
hides (docs/NETWORK.md). ``python -m deploy.netlab run ...`` or ``make net-lab``."""
