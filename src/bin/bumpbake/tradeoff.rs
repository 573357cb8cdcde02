//! `bumpbake tradeoff`: the speed/accuracy trade of every method, measured here.

use std::io::IsTerminal;
use std::path::PathBuf;

use bumpbake::commands::{self, FamilyChoice, InputReport, InputTradeoffOptions, TradeoffOptions};
use bumpbake::heights::EdgeMode;
use bumpbake::tradeoff::{bits_label, Family};
use clap::Args as ClapArgs;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use crate::common::{path_json, print_out, RunArgs};

fn defaults() -> TradeoffOptions {
    TradeoffOptions::default()
}

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    /// Side in texels of the square maps measured.
    #[arg(long, default_value_t = defaults().size)]
    pub size: usize,
    /// Families measured: heights (every height2normal filter), codec (every stored encoding's
    /// round trip), parallax (every parallax method and step count), or all.
    #[arg(long, default_value_t = defaults().family)]
    pub family: FamilyChoice,
    /// Timed runs per method (the median is reported).
    #[arg(long, default_value_t = defaults().repeats)]
    pub repeats: usize,
    /// Time the kernels alone, not whole height2normal runs from a file to a PNG.
    #[arg(long)]
    pub kernel_only: bool,
    /// Also draw the chart (error against throughput, log axes) to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Your own height maps instead of the exact fields: every filter on each, its time and
    /// its agreement with the most accurate filter on that map (no exact answer exists), with
    /// the map's measured properties (bit depth, levels used, spectral content).
    #[arg(long, value_name = "HEIGHT", num_args = 1..,
          conflicts_with_all = ["size", "family", "kernel_only", "plot"])]
    pub input: Vec<PathBuf>,
    /// With --input: the strength S in texels the normals are made with (as height2normal's).
    #[arg(long, requires = "input", allow_negative_numbers = true,
          value_parser = crate::common::parse_f32,
          default_value_t = InputTradeoffOptions::default().strength)]
    pub strength: f32,
    /// With --input: what lies beyond the border (wrap, clamp, mirror), as height2normal's.
    #[arg(long, requires = "input", default_value_t = InputTradeoffOptions::default().edge)]
    pub edge: EdgeMode,
    #[command(flatten)]
    pub run: RunArgs,
}

impl Args {
    /// The library's options for these flags.
    pub fn options(&self) -> TradeoffOptions {
        TradeoffOptions {
            size: self.size,
            family: self.family,
            repeats: self.repeats,
            end_to_end: !self.kernel_only,
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let options = args.options();
    let run = args.run.options();
    // A bar on a terminal only: scripts reading --json or a log get no control characters.
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} {bar:30} {pos}/{len} steps  ETA {eta}  {wide_msg}",
            )
            .expect("a valid template"),
        );
        bar
    });
    let progress = |done: u64, total: u64, what: &str| {
        if let Some(bar) = &bar {
            bar.set_length(total);
            bar.set_position(done);
            bar.set_message(what.to_owned());
        }
    };
    if !args.input.is_empty() {
        let input_options = InputTradeoffOptions {
            strength: args.strength,
            edge: args.edge,
            repeats: args.repeats,
        };
        let result = commands::tradeoff_inputs(&args.input, &input_options, &run, &progress);
        if let Some(bar) = &bar {
            bar.finish_and_clear();
        }
        let reports = result?;
        if args.run.json {
            let out = json!({
                "command": "tradeoff",
                "strength": args.strength,
                "edge": args.edge.name(),
                "repeats": args.repeats,
                "inputs": reports.iter().map(input_json).collect::<Vec<_>>(),
            });
            print_out(format_args!("{out}\n"))?;
        } else {
            for report in &reports {
                print_out(format_args!("{}", input_table(report, &input_options)))?;
            }
        }
        return Ok(());
    }
    let result = commands::tradeoff(&options, args.plot.as_deref(), &run, &progress);
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let report = result?;
    if args.run.json {
        let mut out = json!({
            "command": "tradeoff",
            "size": report.size,
            "threads": report.threads,
            "repeats": report.repeats,
            "fields": report.fields,
            "codec_side": report.codec_side,
            "parallax_side": report.parallax_side,
            "parallax_rays": report.parallax_rays,
            "rows": bumpbake::tradeoff::json(&report.rows),
        });
        if let Some(plot) = &args.plot {
            out["plot"] = path_json(plot);
        }
        print_out(format_args!("{out}\n"))?;
    } else {
        print_out(format_args!(
            "bumpbake tradeoff: {size} x {size} maps, {} threads, median of {} runs; errors against \
             exact normals over the fields {}\n",
            report.threads,
            report.repeats,
            report.fields.join(", "),
            size = report.size,
        ))?;
        if report.rows.iter().any(|r| r.family != Family::Heights) {
            print_out(format_args!(
                "codec: round trips of the same fields' exact normals at {c} x {c}; parallax: \
                 {r} x {r} rays a view angle on the lecture's bumps at {p} x {p}, errors in texels \
                 against the exact intersection\n",
                c = report.codec_side,
                r = report.parallax_rays,
                p = report.parallax_side,
            ))?;
        }
        print_out(format_args!("{}", bumpbake::tradeoff::table(&report.rows)))?;
        if let Some(plot) = &args.plot {
            print_out(format_args!("chart: {}\n", plot.display()))?;
        }
    }
    Ok(())
}

fn stats_json(s: &bumpbake::tradeoff::ErrorStats) -> serde_json::Value {
    json!({ "mean": s.mean, "p99": s.p99, "max": s.max })
}

/// One map of `tradeoff --input` as JSON.
fn input_json(report: &InputReport) -> serde_json::Value {
    let p = &report.properties;
    json!({
        "input": path_json(&report.path),
        "width": report.width,
        "height": report.height,
        "properties": {
            "bits": p.bits,
            "levels_used": p.levels_used,
            "levels": p.levels_used.map(|f| (f * (1u64 << p.bits) as f64).round() as u64),
            "spectral_fraction_above_quarter_nyquist": p.spectral_fraction,
            "steepest_slope": p.steepest_slope,
        },
        "reference": report.reference.name(),
        "reference_fields": report.reference_fields,
        "rows": report.rows.iter().map(|r| json!({
            "filter": r.filter.name(),
            "seconds": r.seconds,
            "mpx_s": r.mpx_s,
            "agreement_deg": stats_json(&r.agreement),
            "predicted_error_deg": stats_json(&r.predicted),
        })).collect::<Vec<_>>(),
        "skipped": report.skipped.iter().map(|(f, why)| json!({
            "filter": f.name(), "why": why,
        })).collect::<Vec<_>>(),
    })
}

/// Three significant digits, scientific below 0.001.
fn num(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x.abs() < 1e-3 {
        format!("{x:.2e}")
    } else if x.abs() >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.4}")
    }
}

/// One map of `tradeoff --input` as a readable table.
fn input_table(report: &InputReport, options: &InputTradeoffOptions) -> String {
    let p = &report.properties;
    let mut out = format!(
        "{}: {} x {}, {} heights, strength {}, edge {}\n",
        report.path.display(),
        report.width,
        report.height,
        bits_label(p.bits),
        options.strength,
        options.edge.name()
    );
    if let Some(used) = p.levels_used {
        out.push_str(&format!(
            "  levels used: {} of {} ({:.3} %; few levels mean wide terraces, flat with steps)\n",
            (used * (1u64 << p.bits) as f64).round(),
            1u64 << p.bits,
            100.0 * used,
        ));
    }
    out.push_str(&format!(
        "  spectral energy above a quarter of Nyquist: {:.4} % ; steepest slope S|grad h|: {:.3}\n",
        100.0 * p.spectral_fraction,
        p.steepest_slope
    ));
    out.push_str(&format!(
        "  reference: {} (lowest mean error on the exact fields {} at this bit depth and slope)\n",
        report.reference.name(),
        report.reference_fields.join(", ")
    ));
    let mut lines = vec![vec![
        "filter".to_string(),
        "ms".into(),
        "Mpx/s".into(),
        "agree mean".into(),
        "agree p99".into(),
        "agree max".into(),
        "pred. mean".into(),
        "pred. max".into(),
    ]];
    for r in &report.rows {
        lines.push(vec![
            r.filter.name().to_string(),
            format!("{:.1}", r.seconds * 1e3),
            format!("{:.1}", r.mpx_s),
            num(r.agreement.mean),
            num(r.agreement.p99),
            num(r.agreement.max),
            num(r.predicted.mean),
            num(r.predicted.max),
        ]);
    }
    out.push_str(&bumpbake::tradeoff::aligned_table(&lines, 1, "  "));
    for (f, why) in &report.skipped {
        out.push_str(&format!("  {}: skipped, {why}\n", f.name()));
    }
    out.push_str(&format!(
        "  agree: angle in degrees to {}'s normals (an agreement, not an error: the map has no \
         exact answer); pred.: error in degrees on the exact fields above; ms: kernel alone, \
         median of {}\n",
        report.reference.name(),
        options.repeats
    ));
    out
}
