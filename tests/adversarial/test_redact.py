"""Issue 9 item 14: a Redis password is never shown, whatever it contains (``/``, ``?``, ``#``,
``@``, ``:``... every printable punctuation), in redact(), FarmConfig.shown/scrub or any error."""

from __future__ import annotations

import random
import string

import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.farm.brokers import farm_config, redact

RNG = random.Random(20240914)


def _password(rng) -> str:
    chars = list(string.punctuation) + rng.sample(string.ascii_letters + string.digits, 12)
    rng.shuffle(chars)
    return "".join(chars)


PASSWORDS = [_password(RNG) for _ in range(40)] + [
    "ab/cd",
    "ab?cd",
    "ab#cd",
    "a@b",
    "p@ss:w/o?r#d",
    "://@",
    "x@host:6379/0",
    "%2F%3F%23",
    "password=x",
]

FORMS = [
    "redis://:{pw}@10.0.0.5:6379/0",
    "redis://farm:{pw}@10.0.0.5:6379/0",
    "rediss://:{pw}@redis.example:6380/1?ssl_cert_reqs=none",
    "redis://10.0.0.5:6379/0?password={pw}",
    "redis://:{pw}@10.0.0.5:notaport/0",
]


def _leaks(text: str, pw: str, url: str = "") -> list[str]:
    """Pieces of ``pw`` (6 characters or more, letters or digits among them) found in ``text``
    (pieces that the rest of ``url``, e.g. its host, also holds do not count)."""
    rest = url.replace(pw, "\0")
    pieces = {pw[i : i + 6] for i in range(len(pw) - 5)} | {pw}
    return sorted(p for p in pieces if p in text and p not in rest and any(c.isalnum() for c in p))


@pytest.mark.parametrize("form", FORMS)
def test_redact_hides_every_generated_password(form):
    for pw in PASSWORDS:
        url = form.format(pw=pw)
        shown = redact(url)
        assert not _leaks(shown, pw, url), (url, shown)
        assert "\n" not in shown


@pytest.mark.parametrize("pw", ["ab/cd1234", "ab?cd1234", "ab#cd1234", "a/b?c#d@e:f"])
def test_the_host_stays_visible(pw):
    shown = redact(f"redis://farm:{pw}@10.0.0.5:6379/0")
    assert shown == "redis://farm:***@10.0.0.5:6379/0"
    assert redact(f"redis://:{pw}@10.0.0.5:6379/0") == "redis://:***@10.0.0.5:6379/0"


def test_plain_urls_are_unchanged():
    for url in ("redis://10.0.0.5:6379/0", "sqla+sqlite:////tmp/farm/broker.sqlite", "redis://farm@h:6379/0"):
        assert redact(url) == url


@pytest.mark.parametrize("form", FORMS)
def test_farm_config_never_shows_the_password(form):
    for pw in PASSWORDS:
        url = form.format(pw=pw)
        try:
            config = farm_config(url)
        except FarmcoatError as exc:
            text = str(exc)
            assert "\n" not in text and not _leaks(text, pw, url), (url, text)
            continue
        assert not _leaks(config.shown, pw, url), (url, config.shown)
        scrubbed = config.scrub(f"AUTH {pw} failed for {url}")
        assert not _leaks(scrubbed, pw, url), (url, scrubbed)
