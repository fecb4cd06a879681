"""qlqg.cosim.zig_cc: zig with a cache of its environment's own and a lib/ tree that outlives the installation."""
import os
import subprocess
import sys

from qlqg.cosim import zig_cc


def _files(root):
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


def test_lib_dir_is_ziglangs_lib_made_once_as_hard_links(tmp_path, monkeypatch):
    """The tree holds exactly ziglang's files, linked where the file system can (here: one file
    system, so the same inodes: the files keep the identity zig checks when the installation is
    replaced); a second call finds it; an incomplete tree (a killed maker) is made anew."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    src, ver = zig_cc._installed_lib()
    lib = zig_cc.lib_dir()
    assert lib == tmp_path / "qlqg-servo" / f"zig-lib-{ver}"
    assert [f for f in _files(lib) if f != ".complete"] == _files(src)
    probe = src / "include" / "stddef.h"
    same_fs = os.stat(src).st_dev == os.stat(tmp_path).st_dev
    assert (os.stat(probe).st_ino == os.stat(lib / "include" / "stddef.h").st_ino) == same_fs
    stamp = (lib / ".complete").stat().st_mtime_ns
    assert zig_cc.lib_dir() == lib and (lib / ".complete").stat().st_mtime_ns == stamp
    (lib / ".complete").unlink()
    (lib / "include" / "stddef.h").unlink()
    assert zig_cc.lib_dir() == lib and (lib / "include" / "stddef.h").is_file() and (lib / ".complete").is_file()
    assert not [p for p in lib.parent.iterdir() if p.name.startswith(".zig-lib-") and p.is_dir()]


def test_zig_compiles_with_the_kept_lib_and_a_users_zig_lib_dir_wins(tmp_path):
    """zig's own headers come from lib_dir() (the preprocessor's line markers say which file it
    read); a ZIG_LIB_DIR set by the user is kept."""
    src = tmp_path / "x.c"
    src.write_text("#include <stddef.h>\nsize_t n;\n")

    def headers(env):
        """The stddef.h files the preprocessor read (its line markers; absolute: run outside the tree)."""
        p = subprocess.run([*zig_cc.CC, "-target", "x86_64-linux-gnu.2.17", "-E", str(src)], capture_output=True,
                           text=True, env=env, timeout=120, cwd=tmp_path)
        assert p.returncode == 0, p.stderr
        return {ln.split('"')[1] for ln in p.stdout.splitlines() if ln.startswith("# ") and "stddef.h" in ln}

    env = {k: v for k, v in os.environ.items() if k != "ZIG_LIB_DIR"}
    assert headers(env) == {str(zig_cc.lib_dir() / "include" / "stddef.h")}
    installed, _ = zig_cc._installed_lib()
    assert headers(dict(env, ZIG_LIB_DIR=str(installed))) == {str(installed / "include" / "stddef.h")}
    assert sys.executable == zig_cc.CC[0]


def test_every_environment_shares_one_zig_cache_per_version_unless_zig_lib_dir_is_the_users(monkeypatch):
    """zig builds from the same lib/ tree in every Python environment, so they share its cache
    (``zig-<version>``) and the objects' keys name zig, not the interpreter; a ZIG_LIB_DIR of the
    user's own keeps a cache of the environment's own."""
    from qlqg.artefacts import objects

    monkeypatch.delenv("ZIG_LIB_DIR", raising=False)
    _, ver = zig_cc._installed_lib()
    assert zig_cc.cache_dir() == zig_cc.user_cache() / f"zig-{ver}"
    other = ("/another/venv/bin/python", *zig_cc.CC[1:])
    assert objects.compiler_id(other) == objects.compiler_id(zig_cc.CC) == ["qlqg.cosim.zig_cc", ver]
    assert objects.compiler_id(("gcc",)) == ["gcc", ver]
    monkeypatch.setenv("ZIG_LIB_DIR", str(zig_cc._installed_lib()[0]))
    own = zig_cc.cache_dir()
    assert own.parent == zig_cc.user_cache() and own.name != f"zig-{ver}" and own.name.startswith("zig-")
