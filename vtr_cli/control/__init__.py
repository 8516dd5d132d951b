"""Path-tracking control: the feedback-linearized law and spatial iterative learning control."""
