//! bumpbake's integration tests, linked into one binary (linking is the slow step on two cores).
//! Each module covers one area; `util` holds the shared helpers.

mod util;

mod height2normal;
mod preview;
