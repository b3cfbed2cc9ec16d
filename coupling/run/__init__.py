"""The coupled run: the driver loop, its events, the theta exchange, safety, balance."""
