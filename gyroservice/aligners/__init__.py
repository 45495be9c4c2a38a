"""Alignment methods. Each is found through the entry-point group ``gyroservice.aligners``
(:func:`gyroservice.aligners.base.methods`)."""
