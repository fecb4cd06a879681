"""Plant files of the tests: a TOML or JSON text written where a test names it."""


def write(tmp_path, text, name="p.toml"):
    """``tmp_path / name`` holding ``text``; its path."""
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path
