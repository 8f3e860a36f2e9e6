"""mimicd."""

from mimicd import quiet

quiet.install()
