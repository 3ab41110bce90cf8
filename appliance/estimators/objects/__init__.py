"""Objects at the site: people and vehicles tracked on the shadow estimator's object mask."""
