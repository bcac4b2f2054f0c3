"""The router reads its environment in one place (``router._settings``), once per process."""

from __future__ import annotations

from pathlib import Path

from router import RouterConfig
from router._settings import RouterSettings, router_settings


def test_settings_parse_the_environment_once(tmp_path: Path) -> None:
    env = {
        "COGREAL_LLM_BASE_URL": "http://127.0.0.1:9/v1",
        "COGREAL_ASR_EMBEDDED": "off",
        "COGREAL_ROUTER_MODE": "llm",
        "COGREAL_MODEL_DIR": str(tmp_path),
    }
    s = RouterSettings.from_env(env)
    assert (s.llm_base_url, s.asr_embedded, s.router_mode, s.models_root) == (
        "http://127.0.0.1:9/v1", False, "llm", tmp_path,
    )  # fmt: skip
    cfg = RouterConfig.from_env(env)
    assert cfg.mode == "llm" and cfg.llm.base_url == "http://127.0.0.1:9/v1" and cfg.asr.embedded is False
    empty = RouterSettings.from_env({})
    assert empty.asr_embedded is None and empty.models_root.name == "models"
    assert RouterConfig.from_env({}).mode == "rules"
    assert router_settings() is router_settings()  # read once, then the same object


def test_llm_response_format_from_the_environment() -> None:
    import pytest
    from pydantic import ValidationError

    assert RouterConfig.from_env({}).llm.response_format == "json_schema"
    cfg = RouterConfig.from_env({"COGREAL_LLM_RESPONSE_FORMAT": "json_object"})
    assert cfg.llm.response_format == "json_object"
    with pytest.raises(ValidationError) as info:
        RouterConfig.from_env({"COGREAL_LLM_RESPONSE_FORMAT": "yaml"})
    assert info.value.errors()[0]["loc"] == ("response_format",)
