"""The session's Prefect server reaches a Prefect imported before it started (test modules import prefect at
collection); without the settings refresh in tests/conftest.py, flows fell back to an ephemeral server that
timed out on the loaded box."""

from __future__ import annotations

from prefect.settings import get_current_settings


def test_prefect_imported_first_sees_the_session_server(prefect_server):
    assert get_current_settings().api.url == prefect_server
