//! One streamed `height2normal` run with the decode stage forced (`DecodeStage`): inline in the
//! band producer, a thread of its own beside `threads - 1` workers, or beside `threads` workers
//! (one thread over `--threads`). What `scripts/bench-decode-stage.sh` times to choose the
//! default (`DecodeStage::plan`).
//!
//!     cargo run --release --example decode_stage -- INPUT OUTPUT.png THREADS inline|thread|beside

use bumpbake::commands::{
    height2normal_tuned, DecodeStage, Height2NormalOptions, RunOptions, StreamTuning,
};
use bumpbake::EdgeMode;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, input, output, threads, stage] = &args[..] else {
        eprintln!("usage: decode_stage INPUT OUTPUT.png THREADS inline|thread|beside");
        std::process::exit(2);
    };
    let decode = match stage.as_str() {
        "inline" => DecodeStage::Inline,
        "thread" => DecodeStage::Thread,
        "beside" => DecodeStage::ThreadBeside,
        _ => panic!("inline, thread or beside"),
    };
    let run = RunOptions {
        threads: threads.parse().expect("a thread count"),
        ..RunOptions::default()
    };
    // clamp: the streamed path at every size (wrap reads small PNGs whole).
    let options = Height2NormalOptions {
        edge: EdgeMode::Clamp,
        ..Height2NormalOptions::default()
    };
    let tuning = StreamTuning {
        decode: Some(decode),
        ..StreamTuning::default()
    };
    let report = height2normal_tuned(input.as_ref(), output.as_ref(), &options, &run, &tuning)
        .expect("height2normal");
    assert_eq!(report.not_streamed, None, "the run must stream");
}
