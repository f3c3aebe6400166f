"""The web viewer (``flowplan view``): :mod:`.document` turns scenes, plans and rollouts into
JSON items, :mod:`.collect` reads the inputs, :mod:`.page` builds the page (served or one
self-contained file), :mod:`.server` serves it; the page itself is ``assets/``."""
