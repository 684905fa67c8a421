"""services/compose_secrets.py: docker compose's credentials, made on the first start in a
folder per user and kept on the next."""
import json
import stat

from services import compose_secrets
from services.access import DEFAULT_LISTEN
from services.manifest import load_manifest

MANIFEST = load_manifest(everything=True)


def _passwords(root):
    return {u: (root / u / "password").read_text() for u in compose_secrets.users(MANIFEST)}


def test_the_first_start_makes_a_private_password_per_user_and_the_routers_dictionary(tmp_path):
    config, made = compose_secrets.ensure(tmp_path, MANIFEST, "flatnav", DEFAULT_LISTEN)
    assert made and config == tmp_path / "router" / "router.json5"
    passwords = _passwords(tmp_path)
    assert len(set(passwords.values())) == len(passwords) and {"sim", "watch"} <= set(passwords)
    for user in passwords:
        assert stat.S_IMODE((tmp_path / user / "password").stat().st_mode) == 0o600
        assert stat.S_IMODE((tmp_path / user).stat().st_mode) == 0o700
    dictionary = (tmp_path / "router" / "users.txt").read_text().splitlines()
    assert sorted(dictionary) == sorted(f"{u}:{p}" for u, p in passwords.items())
    conf = json.loads(config.read_text())
    assert conf["listen"]["endpoints"] == [DEFAULT_LISTEN]
    assert conf["transport"]["auth"]["usrpwd"]["dictionary_file"] == \
        str(tmp_path / "router" / "users.txt")


def test_a_later_start_keeps_them(tmp_path):
    compose_secrets.ensure(tmp_path, MANIFEST, "flatnav", DEFAULT_LISTEN)
    before = _passwords(tmp_path)
    config, made = compose_secrets.ensure(tmp_path, MANIFEST, "flatnav", DEFAULT_LISTEN)
    assert not made and _passwords(tmp_path) == before


def test_a_missing_password_makes_them_all_fresh(tmp_path):
    """A half-made set (a start interrupted, a volume removed) would leave the router's
    dictionary and a service's password apart: everything is made again."""
    compose_secrets.ensure(tmp_path, MANIFEST, "flatnav", DEFAULT_LISTEN)
    before = _passwords(tmp_path)
    (tmp_path / "vision" / "password").unlink()
    _, made = compose_secrets.ensure(tmp_path, MANIFEST, "flatnav", DEFAULT_LISTEN)
    after = _passwords(tmp_path)
    assert made and all(after[u] != before[u] for u in before)
    assert f"vision:{after['vision']}" in (tmp_path / "router" / "users.txt").read_text()


def test_the_image_folders_are_the_routers_and_one_per_user(tmp_path):
    assert compose_secrets.main(["folders", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["router", *compose_secrets.users(MANIFEST)])
