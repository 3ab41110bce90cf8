"""Estimator implementations; each is registered in ``appliance.estimator.ESTIMATORS``."""
