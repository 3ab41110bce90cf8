"""``visitor``: faces at a kiosk recognised by one discriminative model per enrolled person."""
