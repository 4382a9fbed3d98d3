//! Device emulators (see submodules).
