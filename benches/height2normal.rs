//! height2normal throughput.

pub fn run() {}
