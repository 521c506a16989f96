"""``suction dataset push``: upload an exported dataset folder to the Hugging Face Hub.

``huggingface_hub`` is an optional dependency (``pip install 'suction-toolkit[hub]'``), imported
only here and only when pushing, so that reading and building datasets never needs it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from suction_data.dataset.format import CARD, DatasetError
from suction_data.dataset.validate import validate_dataset


class HubApi(Protocol):
    """The two calls of ``huggingface_hub.HfApi`` a push makes (tests pass a recording fake)."""

    def create_repo(
        self, repo_id: str, *, repo_type: str | None = ..., private: bool | None = ..., exist_ok: bool = ...
    ) -> Any: ...

    def upload_folder(
        self,
        *,
        repo_id: str,
        folder_path: str | Path,
        repo_type: str | None = ...,
        revision: str | None = ...,
        commit_message: str | None = ...,
    ) -> Any: ...


@dataclass
class PushReport:
    repo_id: str
    url: str
    files: int
    bytes: int


def _default_api(token: str | None) -> HubApi:
    try:
        import huggingface_hub
    except ImportError:
        raise DatasetError(
            "pushing needs huggingface_hub: pip install 'suction-toolkit[hub]' (or huggingface_hub)"
        ) from None
    token = token or huggingface_hub.get_token()
    if not token:
        raise DatasetError(
            "no Hugging Face token: run `huggingface-cli login`, set HF_TOKEN, or pass --token"
        )
    return huggingface_hub.HfApi(token=token)


def push_dataset(
    root: str | os.PathLike[str],
    repo_id: str,
    *,
    token: str | None = None,
    private: bool = False,
    revision: str | None = None,
    message: str | None = None,
    api: HubApi | None = None,
) -> PushReport:
    """Validate ``root`` and upload it as the dataset repository ``repo_id`` (created if missing).

    Only a dataset that validates is uploaded, so a damaged shard never reaches other labs.
    """
    root = Path(root)
    if repo_id.count("/") != 1 or not all(repo_id.split("/")):
        raise DatasetError(f"repository {repo_id!r} is not of the form OWNER/NAME")
    report = validate_dataset(root)
    if not report.ok:
        raise DatasetError(f"{root} does not validate, not pushing: {report.problems[0]}")
    if not (root / ".gitattributes").is_file() or not (root / CARD).is_file():
        raise DatasetError(f"{root} is not an export: run `suction dataset export {root} --out DIR` first")
    api = api or _default_api(token)
    files = [p for p in root.rglob("*") if p.is_file()]
    try:
        api.create_repo(repo_id, repo_type="dataset", private=private, exist_ok=True)
        result = api.upload_folder(
            folder_path=str(root),
            repo_id=repo_id,
            repo_type="dataset",
            revision=revision,
            commit_message=message or f"Upload suction dataset ({report.rows_checked} rows)",
        )
    except DatasetError:
        raise
    except Exception as exc:  # network, authentication and Hub errors all end the push alike
        raise DatasetError(f"pushing to {repo_id} failed: {type(exc).__name__}: {exc}") from None
    url = str(result) if result else f"https://huggingface.co/datasets/{repo_id}"
    return PushReport(repo_id, url, len(files), sum(p.stat().st_size for p in files))
