"""PyBullet Shadow Hand block-rotation environments; importing registers the gymnasium ids."""
