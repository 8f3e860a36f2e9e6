"""mimicd."""
