//! CLI end to end for height2normal.
