//! A small benchmark harness: medians of repeated runs, printed as aligned tables.
//!
//! Not a statistics package: these machines are shared and noisy, so every table row is a median of
//! several runs taken in the same process, and ratios are formed from medians of the same run.

#![allow(dead_code)]

use std::time::{Duration, Instant};

/// Runs `f` `runs` times (after one warm-up) and returns the median wall time.
pub fn median_time(runs: usize, mut f: impl FnMut()) -> Duration {
    f();
    let mut times: Vec<Duration> = (0..runs.max(1))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed()
        })
        .collect();
    times.sort();
    times[times.len() / 2]
}

/// Megapixels per second for `pixels` processed in `time`.
pub fn mpx_per_s(pixels: usize, time: Duration) -> f64 {
    pixels as f64 / 1e6 / time.as_secs_f64()
}

/// A table with a title and columns, printed in Markdown so it pastes into the README.
pub struct Table {
    title: String,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    pub fn new(title: &str, header: &[&str]) -> Table {
        Table {
            title: title.to_string(),
            header: header.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    pub fn row(&mut self, cells: Vec<String>) {
        self.rows.push(cells);
    }

    pub fn print(&self) {
        let cols = self.header.len();
        let mut widths: Vec<usize> = self.header.iter().map(|h| h.len()).collect();
        for row in &self.rows {
            for (w, c) in widths.iter_mut().zip(row) {
                *w = (*w).max(c.len());
            }
        }
        let line = |cells: &[String]| {
            let parts: Vec<String> = (0..cols)
                .map(|i| {
                    format!(
                        "{:<w$}",
                        cells.get(i).map(String::as_str).unwrap_or(""),
                        w = widths[i]
                    )
                })
                .collect();
            format!("| {} |", parts.join(" | "))
        };
        println!("\n### {}\n", self.title);
        println!("{}", line(&self.header));
        let rule: Vec<String> = widths.iter().map(|w| "-".repeat(*w)).collect();
        println!("| {} |", rule.join(" | "));
        for row in &self.rows {
            println!("{}", line(row));
        }
    }
}

/// Formats a duration in milliseconds.
pub fn ms(d: Duration) -> String {
    format!("{:.1}", d.as_secs_f64() * 1e3)
}
