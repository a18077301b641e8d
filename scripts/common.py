"""Command-line pieces shared by the subcommands: config options and output folders."""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

from models.errors import ConfigError
from models.json_safe import json_safe


def add_config_arguments(
    parser: argparse.ArgumentParser,
    *,
    config_help: str = "YAML config file",
    set_help: str = "override one config field, e.g. --set stairs.rise=0.10 (repeatable)",
) -> None:
    """``--config FILE.yaml`` and repeatable ``--set KEY=VALUE`` (into ``args.overrides``).

    Args:
        parser: The subcommand's parser.
        config_help: Help text of ``--config``.
        set_help: Help text of ``--set``.
    """
    parser.add_argument("--config", metavar="FILE.yaml", help=config_help)
    parser.add_argument(
        "--set", dest="overrides", metavar="KEY=VALUE", action="append", default=[], help=set_help
    )


def prepare_out_dir(path: str | os.PathLike) -> Path:
    """Create the output directory (and check it is writable) or raise ConfigError(--out)."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-"):
            pass
    except OSError as e:
        raise ConfigError("--out", str(path), f"a writable directory ({e.strerror})") from None
    return out


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write a file so that readers see either the old file, nothing, or the whole new one."""
    path = Path(path)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, mode) as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, obj) -> None:
    """Atomic, pretty, strict JSON (NaN / inf become null: :func:`models.json_safe.json_safe`)."""
    text = json.dumps(json_safe(obj), indent=2, sort_keys=False, allow_nan=False)
    write_atomic(path, text + "\n")
