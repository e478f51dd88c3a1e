//! Workspace integration tests (see `integration/`).
