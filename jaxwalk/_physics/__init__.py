"""Physics: smoothing, linear algebra, contact laws, the multibody model and its dynamics."""
