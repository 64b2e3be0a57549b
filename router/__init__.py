"""`plbm-router`: a Zenoh router for a site where several operator-robot sessions share the network."""
