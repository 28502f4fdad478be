"""Where the farm lives: the farm directory, the broker URL, and a password-free way to show it.

With no broker given the farm is embedded: kombu's SQLAlchemy transport over SQLite files in the
farm directory, so ``submit`` and ``worker`` on one machine need nothing started. Past one machine
the broker is Redis (``redis://`` or ``rediss://`` for TLS, a password in the URL if the server
wants one); the farm's own frame state then lives in the same Redis database, so every machine
sees it. The password is never shown: everything printed or logged goes through :func:`redact`.
"""

from __future__ import annotations

import os
import re
import ssl
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qsl, unquote, urlencode, urlsplit, urlunsplit

from ..errors import FarmcoatError

BROKER_ENV = "FARMCOAT_BROKER"
FARM_DIR_ENV = "FARMCOAT_FARM_DIR"
DEFAULT_FARM_DIR = Path("~/.local/share/farmcoat/farm")

#: Query parameters of a rediss:// URL that configure TLS (as redis-py names them).
_TLS_PARAMS = ("ssl_cert_reqs", "ssl_ca_certs", "ssl_certfile", "ssl_keyfile")
_CERT_REQS = {"required": ssl.CERT_REQUIRED, "optional": ssl.CERT_OPTIONAL, "none": ssl.CERT_NONE}


# scheme://USERINFO@rest, USERINFO running to the last "@" (a password may hold "@", "/", "?", "#").
_USERINFO = re.compile(r"(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*://)(?P<userinfo>.*)@(?P<rest>[^@]*)", re.DOTALL)
# A password= query parameter: its value runs to the end (an unencoded "&" or "#" may be part of it).
_QUERY_PASSWORD = re.compile(r"(?i)([?&;]password=).*", re.DOTALL)


def _by_pattern(url: str) -> str:
    """``url`` with the password of its user part and any ``password=`` query value replaced by
    ``***``, found by pattern (no parsing): whatever follows ``user:`` up to the last ``@``."""
    url = _QUERY_PASSWORD.sub(lambda m: m.group(1) + "***", url)
    match = _USERINFO.fullmatch(url)
    if match:
        user, sep, _ = match["userinfo"].partition(":")
        userinfo = f"{user}:***" if sep else match["userinfo"]
        url = f"{match['scheme']}{userinfo}@{match['rest']}"
    return url


def secrets(url: str) -> list[str]:
    """Every text that may be the password of ``url`` (as written and percent-decoded; by
    pattern and by parse), longest first, for scrubbing it out of error messages."""
    url = str(url)
    found = set()
    query = _QUERY_PASSWORD.search(url)
    if query:
        found.add(query.group(0).partition("=")[2])
    match = _USERINFO.fullmatch(_QUERY_PASSWORD.sub("", url))
    if match and ":" in match["userinfo"]:
        found.add(match["userinfo"].partition(":")[2])
    try:
        parts = urlsplit(url)
        if parts.password:
            found.add(parts.password)
        found.update(v for k, v in parse_qsl(parts.query, keep_blank_values=True) if k.lower() == "password")
    except ValueError:
        pass
    found |= {unquote(f) for f in found}
    return sorted((f for f in found if f), key=len, reverse=True)


def redact(url: str) -> str:
    """``url`` with any password replaced by ``***`` (in the user part or a ``password=`` query).

    The password is found by pattern first (everything between ``user:`` after ``://`` and the
    last ``@``; the user name is kept), so characters that confuse a URL parser (``/``, ``?``,
    ``#``, ``@`` in a generated password) never leave part of it visible; the parsed URL is
    checked as well, and any text that may be the password is finally masked wherever it
    appears."""
    url = str(url)
    shown = _by_pattern(url)
    try:
        parts = urlsplit(shown)
        query = parse_qsl(parts.query, keep_blank_values=True)
        if parts.password not in (None, "***") or any(k.lower() == "password" and v != "***" for k, v in query):
            netloc = parts.netloc
            if parts.password is not None:
                netloc = f"{parts.username or ''}:***@{netloc.rpartition('@')[2]}"
            query = [(k, "***" if k.lower() == "password" else v) for k, v in query]
            shown = urlunsplit((parts.scheme, netloc, parts.path, urlencode(query, safe="*/"), parts.fragment))
    except ValueError:
        # Unparsable: show only the scheme, never the rest (it may hold the password).
        return url.split("://", 1)[0] + "://***"
    for secret in secrets(url):
        if secret != "***":
            shown = shown.replace(secret, "***")
    return shown


def _splits(url: str) -> bool:
    try:
        urlsplit(url)
        return True
    except ValueError:
        return False


def farm_dir(path=None) -> Path:
    """The farm directory: ``path`` (--farm-dir), else $FARMCOAT_FARM_DIR, else ~/.local/share/farmcoat/farm."""
    chosen = path or os.environ.get(FARM_DIR_ENV) or DEFAULT_FARM_DIR
    return Path(chosen).expanduser().resolve()


@dataclass(frozen=True)
class FarmConfig:
    """One farm: its directory, broker and result backend (URLs with passwords: show :attr:`shown`)."""

    farm_dir: Path
    broker: str
    backend: str
    kind: str  # "sqlite" (embedded) or "redis"
    tls: dict | None = None  # ssl options for a rediss:// broker, as Celery's broker_use_ssl

    @property
    def shown(self) -> str:
        """The broker URL without its password, for logs and status."""
        return redact(self.broker)

    def scrub(self, text: str) -> str:
        """``text`` (an error message, say) with the broker's password, if any, replaced by ``***``
        (the password as the URL holds it and percent-decoded, found by pattern and by parse)."""
        text = str(text)
        for secret in secrets(self.broker):
            text = text.replace(secret, "***")
        return text

    @property
    def state_url(self) -> str:
        """Where the farm's frame state is kept (an SQLite file, or the Redis database with TLS options)."""
        if self.kind == "sqlite":
            return str(self.farm_dir / "state.sqlite")
        return self._redis_with_tls()

    def _redis_with_tls(self) -> str:
        if not self.tls:
            return self.broker
        parts = urlsplit(self.broker)
        reqs = {v: k for k, v in _CERT_REQS.items()}[self.tls["ssl_cert_reqs"]]
        query = parse_qsl(parts.query) + [("ssl_cert_reqs", reqs)]
        query += [(k, self.tls[k]) for k in _TLS_PARAMS[1:] if self.tls.get(k)]
        return urlunsplit(parts._replace(query=urlencode(query)))


def farm_config(broker: str | None = None, farm_dir_path=None) -> FarmConfig:
    """The farm for ``--broker`` / $FARMCOAT_BROKER (embedded SQLite when neither is given) and
    ``--farm-dir`` / $FARMCOAT_FARM_DIR. Raises :class:`FarmcoatError` for a URL it cannot use."""
    where = "--broker" if broker else f"${BROKER_ENV}"
    url = (broker or os.environ.get(BROKER_ENV) or "").strip()
    root = farm_dir(farm_dir_path)
    if not url:
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FarmcoatError(
                f"farm directory {root}: cannot create ({exc.strerror or exc}); "
                f"choose a writable one with --farm-dir or ${FARM_DIR_ENV}"
            ) from None
        return FarmConfig(
            root, f"sqla+sqlite:///{root / 'broker.sqlite'}", f"db+sqlite:///{root / 'results.sqlite'}", "sqlite"
        )
    hint = ""
    if "@" in url and not (_splits(url) and "@" in urlsplit(url).netloc):
        # The parser did not see the "@" that ends the user part: the password holds / ? or #.
        hint = " (a password holding / ? # or @ must be percent-encoded, e.g. / as %2F)"
    try:
        parts = urlsplit(url)
        _ = parts.port  # raises ValueError for a port that is not a number
    except ValueError as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        for secret in secrets(url):
            reason = reason.replace(secret, "***")
        if any(c in reason for c in "'\"") and hint:
            reason = "bad port or host"  # the parser quotes a piece of the netloc: maybe of the password
        raise FarmcoatError(f"{where}: {redact(url)}: not a valid URL ({reason}){hint}") from None
    if parts.fragment or "@" in parts.path + parts.query.partition("password=")[0]:
        raise FarmcoatError(
            f"{where}: {redact(url)}: not a valid Redis URL ('#' or '@' after the host)"
            f"{hint or ' (a password holding / ? # or @ must be percent-encoded, e.g. / as %2F)'}"
        )
    if parts.scheme not in ("redis", "rediss"):
        raise FarmcoatError(
            f"{where}: {redact(url)}: unsupported broker (use redis://HOST:6379/0, "
            f"rediss:// for TLS, or leave it out for the embedded SQLite farm)"
        )
    if not parts.hostname:
        raise FarmcoatError(f"{where}: {redact(url)}: no host (expected redis://HOST:PORT/DB){hint}")
    db = parts.path.strip("/") or "0"
    if not db.isdigit():
        shown_db = db if not hint else "not a number"
        for secret in secrets(url):
            shown_db = shown_db.replace(secret, "***")
        raise FarmcoatError(f"{where}: {redact(url)}: the database must be a number (got '{shown_db}'){hint}")
    query = dict(parse_qsl(parts.query))
    tls = None
    if parts.scheme == "rediss":
        reqs = query.pop("ssl_cert_reqs", "required").lower().removeprefix("cert_")
        if reqs not in _CERT_REQS:
            raise FarmcoatError(f"{where}: {redact(url)}: ssl_cert_reqs must be required, optional or none")
        tls = {"ssl_cert_reqs": _CERT_REQS[reqs], **{k: query.pop(k) for k in _TLS_PARAMS[1:] if k in query}}
    clean = urlunsplit(parts._replace(path=f"/{db}", query=urlencode(query)))
    return FarmConfig(root, clean, clean, "redis", tls)
