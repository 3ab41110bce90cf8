"""Objects at the site: tracked by their contours, named by their silhouettes."""
