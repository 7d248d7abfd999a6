"""Tracking controllers behind one interface (see :mod:`chaos_patrol.control.base`)."""
