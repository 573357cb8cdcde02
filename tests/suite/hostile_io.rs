//! Hostile inputs to the readers and writers (src/io): each test reproduces a defect a probe
//! found and fails on the code before its fix. Memory is measured in a child process under a
//! data-segment limit (`ulimit -d`, Linux), so a reader that allocates for what it does not
//! need aborts there instead of passing.

use std::path::Path;

use bumpbake::image::{OutputImage, Samples};
use bumpbake::io::{
    decode_image, encode_image, height_from_image, read_height, read_image, write_all_or_none,
    write_image, HeightChannel, Limits,
};
use bumpbake::Error;

use crate::util::{crc32, files_in, png_chunk, s, temp_dir};

// ---------------------------------------------------------------------------------------------
// Helpers: a seeded generator, CRC-32 and Adler-32 from their definitions, PNG chunks, zlib
// streams, files, and a child run under a memory limit.

/// xorshift64*: a fixed sequence for a fixed seed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Adler-32 (RFC 1950).
fn adler32(bytes: &[u8]) -> u32 {
    let (mut a, mut b) = (1u32, 0u32);
    for &x in bytes {
        a = (a + u32::from(x)) % 65521;
        b = (b + a) % 65521;
    }
    (b << 16) | a
}

/// A zlib stream of `data` in stored (uncompressed) deflate blocks.
fn zlib_stored(data: &[u8]) -> Vec<u8> {
    let mut out = vec![0x78, 0x01];
    let blocks: Vec<&[u8]> = if data.is_empty() {
        vec![&[]]
    } else {
        data.chunks(65535).collect()
    };
    for (k, block) in blocks.iter().enumerate() {
        out.push(u8::from(k + 1 == blocks.len()));
        let len = block.len() as u16;
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&(!len).to_le_bytes());
        out.extend_from_slice(block);
    }
    out.extend_from_slice(&adler32(data).to_be_bytes());
    out
}

/// A zlib stream that inflates to `1 + 258 * matches` zero bytes: one fixed-Huffman deflate
/// block of a literal 0 and `matches` copies of (length 258, distance 1), 13 bits each.
fn zlib_zeros(matches: usize) -> Vec<u8> {
    struct Bits {
        out: Vec<u8>,
        acc: u64,
        n: u32,
    }
    impl Bits {
        /// Writes `count` bits of `value`, least significant first (deflate's header fields).
        fn put(&mut self, value: u64, count: u32) {
            self.acc |= value << self.n;
            self.n += count;
            while self.n >= 8 {
                self.out.push(self.acc as u8);
                self.acc >>= 8;
                self.n -= 8;
            }
        }
        /// Writes a Huffman code, most significant bit first.
        fn code(&mut self, code: u64, len: u32) {
            let reversed = (0..len).fold(0, |r, i| r | ((code >> i) & 1) << (len - 1 - i));
            self.put(reversed, len);
        }
    }
    let mut bits = Bits {
        out: vec![0x78, 0x01],
        acc: 0,
        n: 0,
    };
    bits.put(1, 1); // final block
    bits.put(1, 2); // fixed Huffman codes
    bits.code(0x30, 8); // literal 0
    for _ in 0..matches {
        bits.code(0xC0 + (285 - 280), 8); // length 258
        bits.code(0, 5); // distance 1
    }
    bits.code(0, 7); // end of block
    if bits.n > 0 {
        bits.put(0, 8 - bits.n);
    }
    let total = 1 + 258 * matches as u64;
    // Adler-32 of `total` zero bytes: a stays 1, b adds 1 for each byte.
    let adler = (((total % 65521) as u32) << 16) | 1;
    bits.out.extend_from_slice(&adler.to_be_bytes());
    bits.out
}

/// An 8-bit grey PNG, one IDAT, built chunk by chunk; `extra` chunks go before the IDAT.
fn grey_png(width: u32, height: u32, pixels: &[u8], extra: &[Vec<u8>]) -> Vec<u8> {
    png_of(width, height, 1, pixels, extra)
}

/// An 8-bit PNG of `channels` 1 (grey) or 3 (RGB), one IDAT; `extra` chunks go before the IDAT.
fn png_of(width: u32, height: u32, channels: u8, pixels: &[u8], extra: &[Vec<u8>]) -> Vec<u8> {
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, if channels == 3 { 2 } else { 0 }, 0, 0, 0]);
    png.extend(png_chunk(b"IHDR", &ihdr));
    for c in extra {
        png.extend_from_slice(c);
    }
    let mut raw = Vec::new();
    for row in pixels.chunks(width as usize * usize::from(channels)) {
        raw.push(0); // filter: none
        raw.extend_from_slice(row);
    }
    png.extend(png_chunk(b"IDAT", &zlib_stored(&raw)));
    png.extend(png_chunk(b"IEND", &[]));
    png
}

/// An iCCP chunk holding `zlib` as its compressed profile.
fn iccp(zlib: &[u8]) -> Vec<u8> {
    let mut data = b"profile\0\0".to_vec();
    data.extend_from_slice(zlib);
    png_chunk(b"iCCP", &data)
}

fn limits(max_pixels: u64) -> Limits {
    Limits {
        max_pixels,
        ..Limits::default()
    }
}

/// The heights both readers give for `bytes` stored as `name`: `read_height` on the file (the
/// streamed PNG path) and the whole-image decoder with the same extraction.
type Heights = bumpbake::Result<Vec<f32>>;
fn both_paths(dir: &Path, name: &str, bytes: &[u8]) -> (Heights, Heights) {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    let limits = Limits::default();
    let streamed =
        read_height(&path, HeightChannel::Luma, &limits).map(|(map, _)| map.data().to_vec());
    let whole = decode_image(bytes, &path, &limits)
        .and_then(|image| height_from_image(&image, HeightChannel::Luma))
        .map(|map| map.data().to_vec());
    (streamed, whole)
}

/// Runs the binary with `args` in a child whose data segment (heap and anonymous maps) is
/// limited to `mib` MiB.
#[cfg(target_os = "linux")]
fn run_limited(mib: u64, args: &[&str]) -> std::process::Output {
    std::process::Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -d {} && exec \"$0\" \"$@\"", mib * 1024))
        .arg(crate::util::bin())
        .args(args)
        .output()
        .expect("run sh")
}

#[cfg(target_os = "linux")]
fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

// ---------------------------------------------------------------------------------------------
// 6. OpenEXR: only the channels bumpbake uses are read.

/// An OpenEXR scan-line image, ZIP compressed, of the named f32 channels.
fn exr_bytes(width: usize, height: usize, channels: Vec<(String, Vec<f32>)>) -> Vec<u8> {
    use exr::prelude::*;
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = channels
        .into_iter()
        .map(|(name, v)| AnyChannel::new(name.as_str(), FlatSamples::F32(v)))
        .collect();
    let layer = Layer::new(
        (width, height),
        LayerAttributes::default(),
        Encoding {
            compression: Compression::ZIP16,
            blocks: Blocks::ScanLines,
            line_order: LineOrder::Increasing,
        },
        AnyChannels::sort(list),
    );
    let mut out = std::io::Cursor::new(Vec::new());
    Image::from_layer(layer)
        .write()
        .to_buffered(&mut out)
        .unwrap();
    out.into_inner()
}

/// A recognisable value for texel `i` of channel `c`.
fn texel_value(c: usize, i: usize) -> f32 {
    (c * 1000 + i) as f32 / 64.0
}

#[test]
fn exr_reads_y_among_many_channels_exactly() {
    let (w, h) = (13, 7);
    let mut channels: Vec<(String, Vec<f32>)> = (0..40)
        .map(|k| {
            (
                format!("extra{k:02}"),
                (0..w * h).map(|i| -texel_value(k, i)).collect(),
            )
        })
        .collect();
    // Lower case: names match without case, as before.
    channels.push(("y".into(), (0..w * h).map(|i| texel_value(7, i)).collect()));
    let bytes = exr_bytes(w, h, channels);
    let image = decode_image(&bytes, Path::new("many.exr"), &Limits::default()).unwrap();
    assert_eq!((image.width(), image.height(), image.channels()), (w, h, 1));
    let expected: Vec<f32> = (0..w * h).map(|i| texel_value(7, i)).collect();
    assert_eq!(image.samples(), &Samples::F32(expected));
}

#[test]
fn exr_reads_rgba_in_order_among_other_channels() {
    let (w, h) = (9, 5);
    let names = ["A", "B", "G", "R", "Z", "depth", "mask"];
    let channels = names
        .iter()
        .enumerate()
        .map(|(c, n)| {
            (
                n.to_string(),
                (0..w * h).map(|i| texel_value(c, i)).collect(),
            )
        })
        .collect();
    let bytes = exr_bytes(w, h, channels);
    let image = decode_image(&bytes, Path::new("rgba.exr"), &Limits::default()).unwrap();
    assert_eq!(image.channels(), 4);
    // Interleaved R G B A, whatever the order of the channels in the file (sorted by name).
    let source = |name: &str| names.iter().position(|n| *n == name).unwrap();
    let expected: Vec<f32> = (0..w * h)
        .flat_map(|i| ["R", "G", "B", "A"].map(|n| texel_value(source(n), i)))
        .collect();
    assert_eq!(image.samples(), &Samples::F32(expected));
}

#[test]
fn exr_block_of_all_channels_is_checked_against_the_limit() {
    // 64 x 64, Y and 199 more f32 channels: a ZIP block of 16 lines of all of them takes
    // 16 * 64 * 200 * 4 = 819200 bytes, 50 times what the Y channel alone takes (16384 bytes):
    // the decoder holds that block, so the memory check counts it.
    let (w, h) = (64, 64);
    let channels = (0..200)
        .map(|k| {
            let name = if k == 0 {
                "Y".into()
            } else {
                format!("c{k:03}")
            };
            (name, vec![0.25f32; w * h])
        })
        .collect();
    let bytes = exr_bytes(w, h, channels);
    // With the Y channel read (4 bytes a sample, twice: `decode_exr`) and the file's bytes, the
    // block is what decides: one byte short of all three, refused; at their sum, read.
    let needed = (w * h * 8) as u64 + bytes.len() as u64 + 819200;
    let at = |max_memory| Limits {
        max_memory,
        ..Limits::default()
    };
    let err = decode_image(&bytes, Path::new("wide.exr"), &at(needed - 1)).unwrap_err();
    let message = err.to_string();
    assert!(message.starts_with("wide.exr: "), "{message}");
    assert!(message.contains(&format!("{needed} bytes")), "{message}");
    assert!(message.contains("`max-memory`"), "{message}");
    let image = decode_image(&bytes, Path::new("wide.exr"), &at(needed)).unwrap();
    assert_eq!(image.samples(), &Samples::F32(vec![0.25; w * h]));
}

#[cfg(target_os = "linux")]
#[test]
fn exr_with_many_channels_is_read_in_little_memory() {
    // 256 x 256, Y and 199 f32 channels of zeros: decoding every channel takes 50 MiB; Y alone
    // 256 KiB. The child gets 32 MiB of data segment.
    let (w, h) = (256, 256);
    let channels = (0..200)
        .map(|k| {
            let name = if k == 0 {
                "Y".into()
            } else {
                format!("z{k:03}")
            };
            let v = if k == 0 {
                (0..w * h).map(|i| (i % 97) as f32 / 97.0).collect()
            } else {
                vec![0.0; w * h]
            };
            (name, v)
        })
        .collect();
    let dir = temp_dir();
    let input = dir.path().join("many.exr");
    std::fs::write(&input, exr_bytes(w, h, channels)).unwrap();
    let output = dir.path().join("n.png");
    let out = run_limited(
        32,
        &[
            "height2normal",
            "--threads",
            "1",
            s(&input),
            "-o",
            s(&output),
        ],
    );
    assert!(out.status.success(), "{:?}: {}", out.status, stderr(&out));
    assert!(output.is_file());
}

// ---------------------------------------------------------------------------------------------
// 7. No file is read in full before its header is checked, nor beyond its bound.

/// A TGA header: uncompressed grey, 8 bits, top-left origin.
fn tga_header(width: u16, height: u16) -> Vec<u8> {
    let mut h = vec![0u8, 0, 3, 0, 0, 0, 0, 0, 0, 0, 0, 0];
    h.extend_from_slice(&width.to_le_bytes());
    h.extend_from_slice(&height.to_le_bytes());
    h.extend_from_slice(&[8, 0x20]);
    h
}

#[cfg(target_os = "linux")]
#[test]
fn a_sparse_vast_tga_is_refused_from_its_header_in_little_memory() {
    // A 2 GiB sparse file whose header claims 65535 x 65535: refused after its first bytes, in
    // a child with 64 MiB of data segment (reading it whole needs 2 GiB).
    let dir = temp_dir();
    let path = dir.path().join("vast.tga");
    let file = std::fs::File::create(&path).unwrap();
    use std::io::Write;
    (&file).write_all(&tga_header(65535, 65535)).unwrap();
    file.set_len(2 << 30).unwrap();
    let out = run_limited(64, &["check", "--max-pixels", "16", s(&path)]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let message = stderr(&out);
    assert!(
        message.contains("vast.tga: image is 65535 x 65535"),
        "{message}"
    );
}

#[cfg(target_os = "linux")]
#[test]
fn endless_devices_are_refused_without_reading_them() {
    // /dev/zero never ends: the readers must stop after its first bytes, whatever its name says
    // it is (a TGA of zeros has no pixels; the other formats have signatures it lacks).
    // The old reader ran out of memory and said so ("out of memory"); each must give the
    // reason its first bytes show.
    let dir = temp_dir();
    let mut paths = vec![(
        std::path::PathBuf::from("/dev/zero"),
        "not a recognised image",
    )];
    for (ext, reason) in [
        ("tga", "image has no pixels (0 x 0)"),
        ("png", "cannot decode image"),
        ("exr", "cannot decode OpenEXR"),
        ("jpg", "cannot decode image"),
        ("tif", "cannot decode image"),
    ] {
        let link = dir.path().join(format!("zero.{ext}"));
        std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
        paths.push((link, reason));
    }
    for (path, reason) in &paths {
        for command in ["check", "height2normal"] {
            let output = dir.path().join("out.png");
            let mut args = vec![command, s(path)];
            if command == "height2normal" {
                args.extend(["-o", s(&output)]);
            }
            let out = run_limited(64, &args);
            assert_eq!(out.status.code(), Some(1), "{args:?}: {}", stderr(&out));
            let expected = format!("{}: {reason}", s(path));
            assert!(
                stderr(&out).contains(&expected),
                "{args:?}: {}",
                stderr(&out)
            );
        }
    }
}

#[test]
fn a_file_longer_than_its_header_needs_is_refused_naming_the_bound() {
    // A 4 x 4 TGA may take 32 bytes a pixel and 64 MiB of metadata (read_image's documented
    // bound): 512 + 67108864 bytes. The file is sparse past its pixels.
    let bound = 4 * 4 * 32 + (64 << 20);
    let dir = temp_dir();
    let path = dir.path().join("padded.tga");
    let mut bytes = tga_header(4, 4);
    bytes.extend((0..16).map(|i| i * 16));
    std::fs::write(&path, &bytes).unwrap();
    let file = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    file.set_len(bound + 1).unwrap();
    let err = read_image(&path, &Limits::default()).unwrap_err();
    assert!(
        matches!(err, Error::FileTooLarge { limit, .. } if limit == bound),
        "{err:?}"
    );
    let message = err.to_string();
    assert!(
        message.starts_with(&format!(
            "{}: file is larger than {bound} bytes",
            path.display()
        )),
        "{message}"
    );
    assert!(message.contains("4 x 4 TGA"), "{message}");
    // At the bound exactly, it is read: the trailing zeros are not pixels.
    file.set_len(bound).unwrap();
    let image = read_image(&path, &Limits::default()).unwrap();
    assert_eq!((image.width(), image.height()), (4, 4));
    let expected: Vec<u8> = (0..16).map(|i| i * 16).collect();
    assert_eq!(image.samples(), &Samples::U8(expected));
}

#[test]
fn a_file_past_the_first_bytes_is_read_without_a_pixel_limit() {
    // With no limit (`max-pixels` u64::MAX) the bound saturates rather than overflows: a
    // 256 x 256 TGA (65554 bytes, past the first 64 KiB) is read whole.
    let dir = temp_dir();
    let path = dir.path().join("wide.tga");
    let mut bytes = tga_header(256, 256);
    bytes.extend((0..256 * 256).map(|i| (i % 251) as u8));
    std::fs::write(&path, &bytes).unwrap();
    let image = read_image(&path, &limits(u64::MAX)).unwrap();
    assert_eq!(image.samples(), &Samples::U8(bytes[18..].to_vec()));
}

#[cfg(unix)]
#[test]
fn an_endless_pipe_is_read_only_to_its_bound() {
    // A FIFO fed a 4 x 4 TGA and then zeros without end: read to one byte past the bound
    // (512 + 64 MiB) and refused. The writer stops when the reader closes the pipe.
    let dir = temp_dir();
    let fifo = dir.path().join("endless.tga");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if !made.is_ok_and(|s| s.success()) {
        eprintln!("mkfifo unavailable; skipped");
        return;
    }
    let writer_path = fifo.clone();
    let writer = std::thread::spawn(move || {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open(writer_path)
            .unwrap();
        let mut sent = tga_header(4, 4);
        sent.extend([7u8; 16]);
        let zeros = vec![0u8; 1 << 16];
        let mut total = 0u64;
        while f.write_all(&sent).is_ok() {
            total += sent.len() as u64;
            sent = zeros.clone();
            if total > 1 << 30 {
                break; // the reader did not stop
            }
        }
        total
    });
    let err = read_image(&fifo, &Limits::default()).unwrap_err();
    let written = writer.join().unwrap();
    assert!(
        matches!(err, Error::FileTooLarge { limit, .. } if limit == 512 + (64 << 20)),
        "{err:?}"
    );
    assert!(written < 1 << 30, "the reader went on to {written} bytes");
}

#[test]
fn a_header_beyond_the_first_bytes_falls_back_on_the_max_pixels_bound() {
    // A JPEG whose frame header lies past 64 KiB of application segments: its size is unknown
    // when the bound is set, so the bound is 32 bytes for each of `max-pixels` pixels and
    // 64 MiB. Within it the file is read; one byte longer it is refused, naming `max-pixels`.
    let mut jpeg = small_jpeg(8, 8, 90, false);
    let mut app = Vec::new();
    for _ in 0..2 {
        app.extend_from_slice(&[0xFF, 0xEF, 0xFF, 0xFF]);
        app.extend(std::iter::repeat_n(0x20u8, 65533));
    }
    jpeg.splice(2..2, app);
    let max_pixels = 64;
    let bound = max_pixels * 32 + (64 << 20);
    let dir = temp_dir();
    let path = dir.path().join("late.jpg");
    std::fs::write(&path, &jpeg).unwrap();
    let image = read_image(&path, &limits(max_pixels)).unwrap();
    assert_eq!((image.width(), image.height()), (8, 8));
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(bound + 1)
        .unwrap();
    let err = read_image(&path, &limits(max_pixels)).unwrap_err();
    assert!(
        matches!(err, Error::FileTooLarge { limit, .. } if limit == bound),
        "{err:?}"
    );
    assert!(err.to_string().contains("raise `max-pixels`"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// 8. The PNG ICC profile is detected, never inflated.

#[test]
fn png_icc_profile_is_reported_whatever_its_inflated_size() {
    // A 4 KiB profile in an 8 x 8 image read with `max-pixels` 64: the old decoder allowed the
    // profile 8 bytes a pixel (512) and dropped it silently.
    let dir = temp_dir();
    let pixels = vec![128u8; 64];
    let tagged = grey_png(8, 8, &pixels, &[iccp(&zlib_stored(&[0x55; 4096]))]);
    let plain = grey_png(8, 8, &pixels, &[]);
    for (bytes, icc) in [(&tagged, true), (&plain, false)] {
        let path = dir.path().join("tagged.png");
        std::fs::write(&path, bytes).unwrap();
        let image = decode_image(bytes, &path, &limits(64)).unwrap();
        assert_eq!(image.tags().icc, icc);
        let (_, info) = read_height(&path, HeightChannel::Luma, &limits(64)).unwrap();
        assert_eq!(info.tags.icc, icc);
        assert_eq!(read_image(&path, &limits(64)).unwrap().tags().icc, icc);
    }
}

#[cfg(target_os = "linux")]
#[test]
fn a_png_icc_profile_inflating_to_128_mib_costs_no_memory() {
    // A 0.8 MB iCCP chunk that inflates to 128 MiB of zeros, in a child with 32 MiB of data
    // segment: `check` still reports the profile.
    let matches = (128usize << 20) / 258;
    let png = png_of(8, 8, 3, &[128; 192], &[iccp(&zlib_zeros(matches))]);
    let dir = temp_dir();
    let path = dir.path().join("bomb.png");
    std::fs::write(&path, png).unwrap();
    let out = run_limited(32, &["check", "--threads", "1", s(&path)]);
    assert!(
        out.status.code() == Some(0),
        "{:?}: {}",
        out.status,
        stderr(&out)
    );
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(report.contains("ICC profile"), "{report}");
}

#[test]
fn the_zlib_helpers_inflate_as_claimed() {
    // The hand-made streams above are what they claim (the png crate inflates them as image
    // data): a stored stream of a gradient and a fixed-Huffman stream of 1 + 258 * 3 zeros.
    let raw: Vec<u8> = (0..4 * 3).map(|i| (i * 20) as u8).collect();
    let png = grey_png(4, 3, &raw, &[]);
    let image = decode_image(&png, Path::new("g.png"), &Limits::default()).unwrap();
    assert_eq!(image.samples(), &Samples::U8(raw));
    // 775 zeros = 25 rows of a 30-pixel grey image, filter byte included (31 bytes a row).
    let zeros = zlib_zeros(3);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = 30u32.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&25u32.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
    png.extend(png_chunk(b"IHDR", &ihdr));
    png.extend(png_chunk(b"IDAT", &zeros));
    png.extend(png_chunk(b"IEND", &[]));
    let image = decode_image(&png, Path::new("z.png"), &Limits::default()).unwrap();
    assert_eq!(image.samples(), &Samples::U8(vec![0; 750]));
}

// ---------------------------------------------------------------------------------------------
// 10. The streamed PNG heights verify the checksums the whole-image decoder verifies.

/// A 16-bit grey PNG of noise, written by the library's own encoder.
fn noisy_png16(width: usize, height: usize, seed: u64) -> Vec<u8> {
    let mut rng = Rng(seed);
    let samples = (0..width * height).map(|_| rng.next() as u16).collect();
    let image = OutputImage {
        width,
        height,
        channels: 1,
        samples: Samples::U16(samples),
    };
    encode_image(&image, Path::new("noise.png")).unwrap()
}

#[test]
fn streamed_and_whole_png_readers_agree_on_200_bit_flips() {
    let png = noisy_png16(16, 12, 7);
    let dir = temp_dir();
    let (streamed, whole) = both_paths(dir.path(), "clean.png", &png);
    assert_eq!(streamed.unwrap(), whole.unwrap());
    let mut rng = Rng(0x5eed);
    let (mut refused, mut accepted) = (0, 0);
    for _ in 0..200 {
        let mut bytes = png.clone();
        let at = rng.below(bytes.len());
        bytes[at] ^= 1 << rng.below(8);
        match both_paths(dir.path(), "flip.png", &bytes) {
            (Err(a), Err(b)) => {
                refused += 1;
                assert!(a.to_string().contains("flip.png"), "{a}");
                assert!(b.to_string().contains("flip.png"), "{b}");
            }
            (Ok(a), Ok(b)) => {
                accepted += 1;
                assert_eq!(a, b, "flip at byte {at}");
            }
            (a, b) => panic!("flip at byte {at}: streamed {a:?}, whole {b:?}"),
        }
    }
    // Every flip in a chunk is caught by its CRC; noise fills the file, so most flips are.
    assert!(refused > 150, "{refused} refused, {accepted} accepted");
}

#[test]
fn a_flip_in_the_last_idat_crc_or_the_adler32_is_refused_by_both_paths() {
    let png = noisy_png16(16, 12, 11);
    // The layout: signature, IHDR (25 bytes), then the IDAT png_chunk(s); find the last IDAT.
    let mut at = 8;
    let mut last_idat = None;
    while at + 8 <= png.len() {
        let len = u32::from_be_bytes(png[at..at + 4].try_into().unwrap()) as usize;
        if &png[at + 4..at + 8] == b"IDAT" {
            last_idat = Some((at, len));
        }
        at += 12 + len;
    }
    let (start, len) = last_idat.expect("an IDAT");
    let data_end = start + 8 + len;
    let dir = temp_dir();
    // A bit of the CRC itself.
    let mut bytes = png.clone();
    bytes[data_end + 3] ^= 0x10;
    let (streamed, whole) = both_paths(dir.path(), "crc.png", &bytes);
    assert!(
        streamed.is_err() && whole.is_err(),
        "{streamed:?} / {whole:?}"
    );
    // A bit of the Adler-32 (the zlib stream's last 4 bytes), with the CRC made right again:
    // only the zlib checksum tells.
    let mut bytes = png.clone();
    bytes[data_end - 1] ^= 0x01;
    let crc = crc32(&bytes[start + 4..data_end]);
    bytes[data_end..data_end + 4].copy_from_slice(&crc.to_be_bytes());
    let (streamed, whole) = both_paths(dir.path(), "adler.png", &bytes);
    assert!(
        streamed.is_err() && whole.is_err(),
        "{streamed:?} / {whole:?}"
    );
    // The same bytes with the Adler-32 untouched are read (the rewrite itself is sound).
    let mut bytes = png.clone();
    let crc = crc32(&bytes[start + 4..data_end]);
    bytes[data_end..data_end + 4].copy_from_slice(&crc.to_be_bytes());
    let (streamed, whole) = both_paths(dir.path(), "same.png", &bytes);
    assert_eq!(streamed.unwrap(), whole.unwrap());
}

// ---------------------------------------------------------------------------------------------
// 11. Truncated and forged JPEGs are refused.

/// A JPEG of noise (or a flat grey when `flat`) from the image crate's baseline encoder.
fn small_jpeg(width: u32, height: u32, quality: u8, flat: bool) -> Vec<u8> {
    let mut rng = Rng(u64::from(width * 1000 + height));
    let pixels: Vec<u8> = (0..width * height * 3)
        .map(|_| if flat { 128 } else { rng.next() as u8 })
        .collect();
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality)
        .encode(&pixels, width, height, image::ExtendedColorType::Rgb8)
        .unwrap();
    out
}

#[test]
fn every_cut_of_a_jpeg_is_refused() {
    let jpeg = small_jpeg(48, 32, 90, false);
    let image = decode_image(&jpeg, Path::new("whole.jpg"), &Limits::default()).unwrap();
    assert_eq!((image.width(), image.height()), (48, 32));
    for len in 0..jpeg.len() {
        let err = decode_image(&jpeg[..len], Path::new("cut.jpg"), &Limits::default()).expect_err(
            &format!("a cut at {len} of {} bytes was accepted", jpeg.len()),
        );
        assert!(err.to_string().starts_with("cut.jpg: "), "{err}");
    }
}

#[test]
fn a_jpeg_frame_claiming_more_blocks_than_its_data_holds_is_refused() {
    let jpeg = small_jpeg(48, 32, 90, false);
    // The baseline frame header (FF C0, length, precision, then height and width).
    let sof = jpeg.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
    let mut forged = jpeg.clone();
    forged[sof + 5..sof + 9].copy_from_slice(&[0x20, 0x00, 0x20, 0x00]);
    let err = decode_image(&forged, Path::new("forged.jpg"), &Limits::default()).unwrap_err();
    let message = err.to_string();
    assert!(
        message.starts_with("forged.jpg: JPEG scan data is"),
        "{message}"
    );
    assert!(message.contains("8192 x 8192"), "{message}");
    // With a limit below its claim, the size is what is refused.
    let err = decode_image(&forged, Path::new("forged.jpg"), &limits(1 << 20)).unwrap_err();
    assert!(
        matches!(
            err,
            Error::TooLarge {
                width: 8192,
                height: 8192,
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn valid_jpegs_pass_the_scan_data_bound() {
    // The most compressible content at the lowest quality, at sizes with partial blocks and
    // MCUs: the bound (2 bits a block) must not refuse any.
    for (w, h) in [(1, 1), (7, 9), (17, 33), (256, 256), (640, 8)] {
        for (quality, flat) in [(1, true), (50, true), (95, false)] {
            let jpeg = small_jpeg(w, h, quality, flat);
            let image = decode_image(&jpeg, Path::new("ok.jpg"), &Limits::default())
                .unwrap_or_else(|e| panic!("{w} x {h} q{quality}: {e}"));
            assert_eq!((image.width(), image.height()), (w as usize, h as usize));
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 14a. PNG size refusals name the size and the limit.

#[test]
fn png_above_the_limit_is_refused_naming_its_size() {
    // RGB: a row (300 bytes) is above what the old decoder allowed for 16 pixels (128 bytes),
    // so it failed inside the decoder with "limits are exceeded".
    let png = png_of(100, 100, 3, &[0; 30000], &[]);
    let dir = temp_dir();
    let path = dir.path().join("big.png");
    std::fs::write(&path, &png).unwrap();
    let errors = [
        decode_image(&png, &path, &limits(16)).unwrap_err(),
        read_image(&path, &limits(16)).unwrap_err(),
        read_height(&path, HeightChannel::Luma, &limits(16)).unwrap_err(),
    ];
    for err in errors {
        assert!(
            matches!(
                err,
                Error::TooLarge {
                    width: 100,
                    height: 100,
                    limit: 16,
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(
            err.to_string().contains("100 x 100 = 10000 pixels"),
            "{err}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// 14e. Float TIFF heights.

fn tiff_of<C: tiff::encoder::colortype::ColorType>(w: u32, h: u32, data: &[C::Inner]) -> Vec<u8>
where
    [C::Inner]: tiff::encoder::TiffValue,
{
    let mut out = std::io::Cursor::new(Vec::new());
    tiff::encoder::TiffEncoder::new(&mut out)
        .unwrap()
        .write_image::<C>(w, h, data)
        .unwrap();
    out.into_inner()
}

/// A little-endian, uncompressed, one-strip grey TIFF of 16-bit IEEE floats (`bits`), built tag
/// by tag.
fn f16_tiff(width: u16, height: u16, bits: &[u16]) -> Vec<u8> {
    let data: Vec<u8> = bits.iter().flat_map(|b| b.to_le_bytes()).collect();
    let entries: [(u16, u16, u32); 10] = [
        (256, 3, width.into()),      // ImageWidth
        (257, 3, height.into()),     // ImageLength
        (258, 3, 16),                // BitsPerSample
        (259, 3, 1),                 // Compression: none
        (262, 3, 1),                 // Photometric: black is zero
        (273, 4, 8),                 // StripOffsets: right after the header
        (277, 3, 1),                 // SamplesPerPixel
        (278, 3, height.into()),     // RowsPerStrip
        (279, 4, data.len() as u32), // StripByteCounts
        (339, 3, 3),                 // SampleFormat: IEEE float
    ];
    let mut out = b"II*\0".to_vec();
    out.extend_from_slice(&(8 + data.len() as u32).to_le_bytes());
    out.extend_from_slice(&data);
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    for (tag, kind, value) in entries {
        out.extend_from_slice(&tag.to_le_bytes());
        out.extend_from_slice(&kind.to_le_bytes());
        out.extend_from_slice(&1u32.to_le_bytes());
        if kind == 3 {
            out.extend_from_slice(&(value as u16).to_le_bytes());
            out.extend_from_slice(&[0, 0]);
        } else {
            out.extend_from_slice(&value.to_le_bytes());
        }
    }
    out.extend_from_slice(&0u32.to_le_bytes());
    out
}

#[test]
fn float_tiff_heights_are_read_as_f32() {
    use tiff::encoder::colortype::{Gray32Float, Gray64Float, RGB32Float};
    let dir = temp_dir();
    let heights = [-0.5f32, 0.0, 1e-3, 3.25, 1.0, 0.75];
    let cases: Vec<(&str, Vec<u8>, usize, Vec<f32>)> = vec![
        (
            "grey32.tif",
            tiff_of::<Gray32Float>(3, 2, &heights),
            1,
            heights.to_vec(),
        ),
        (
            "grey64.tif",
            tiff_of::<Gray64Float>(3, 2, &heights.map(f64::from)),
            1,
            heights.to_vec(),
        ),
        (
            "rgb32.tif",
            tiff_of::<RGB32Float>(2, 1, &[0.5, -1.0, 2.0, 0.25, 0.125, 4.0]),
            3,
            vec![0.5, -1.0, 2.0, 0.25, 0.125, 4.0],
        ),
        // IEEE half bits: 0.5, 1.0, -2.0, 0.25, 65504 (the largest), 2^-24 (the smallest).
        (
            "grey16.tif",
            f16_tiff(3, 2, &[0x3800, 0x3C00, 0xC000, 0x3400, 0x7BFF, 0x0001]),
            1,
            vec![0.5, 1.0, -2.0, 0.25, 65504.0, 2f32.powi(-24)],
        ),
    ];
    for (name, bytes, channels, samples) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, &bytes).unwrap();
        let image = read_image(&path, &Limits::default()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(image.channels(), channels, "{name}");
        assert_eq!(image.samples(), &Samples::F32(samples.clone()), "{name}");
        assert_eq!(image.info().bits, 32, "{name}");
        if channels == 1 {
            let (map, _) = read_height(&path, HeightChannel::Luma, &Limits::default()).unwrap();
            assert_eq!(map.data(), &samples[..], "{name}");
        }
    }
}

#[test]
fn float_tiff_above_the_limit_is_refused_naming_its_size() {
    use tiff::encoder::colortype::Gray32Float;
    let bytes = tiff_of::<Gray32Float>(10, 10, &[0.5; 100]);
    let err = decode_image(&bytes, Path::new("f.tif"), &limits(99)).unwrap_err();
    assert!(
        matches!(
            err,
            Error::TooLarge {
                width: 10,
                height: 10,
                limit: 99,
                ..
            }
        ),
        "{err:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// 14f and the EXR writer: errors name what the user named.

fn tiny_image() -> OutputImage {
    OutputImage {
        width: 2,
        height: 1,
        channels: 3,
        samples: Samples::U8(vec![1, 2, 3, 4, 5, 6]),
    }
}

#[test]
fn a_missing_output_directory_is_named_not_the_temporary_file() {
    let dir = temp_dir();
    let missing = dir.path().join("nodir");
    let target = missing.join("out.png");
    let expected = format!(
        "{}: directory {} does not exist",
        target.display(),
        missing.display()
    );
    let err = write_image(&tiny_image(), &target).unwrap_err();
    assert_eq!(err.to_string(), expected);
    let bytes = encode_image(&tiny_image(), &target).unwrap();
    let err = write_all_or_none(vec![(target.clone(), bytes)]).unwrap_err();
    assert_eq!(err.to_string(), expected);
    // A file where the directory should be.
    let file = dir.path().join("plain");
    std::fs::write(&file, b"x").unwrap();
    let err = write_image(&tiny_image(), &file.join("out.png")).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "{}: {} is not a directory",
            file.join("out.png").display(),
            file.display()
        )
    );
    assert_eq!(crate::util::files_in(dir.path()), ["plain"]);
}

#[test]
fn an_exr_encoding_failure_says_encode() {
    // An image without pixels: the exr crate refuses to write it.
    let empty = OutputImage {
        width: 0,
        height: 0,
        channels: 1,
        samples: Samples::F32(Vec::new()),
    };
    let err = encode_image(&empty, Path::new("empty.exr")).unwrap_err();
    assert!(matches!(err, Error::ExrEncode { .. }), "{err:?}");
    let message = err.to_string();
    assert!(
        message.starts_with("empty.exr: cannot encode OpenEXR: "),
        "{message}"
    );
}

// ---------------------------------------------------------------------------------------------
// 15. The memory budget (`max-memory`): refused from the header, before any allocation.

/// A little-endian, uncompressed, one-strip 16-bit grey TIFF whose header claims `width` x
/// `height` pixels but whose strip holds 200 bytes, built tag by tag.
fn forged_tiff(width: u32, height: u32) -> Vec<u8> {
    // (tag, type: 3 SHORT or 4 LONG, value); a SHORT is the low half of the little-endian field.
    let data_offset = 8 + 2 + 9 * 12 + 4;
    let entries: [(u16, u16, u32); 9] = [
        (256, 4, width),       // ImageWidth
        (257, 4, height),      // ImageLength
        (258, 3, 16),          // BitsPerSample
        (259, 3, 1),           // Compression: none
        (262, 3, 1),           // PhotometricInterpretation: black is zero
        (273, 4, data_offset), // StripOffsets
        (277, 3, 1),           // SamplesPerPixel
        (278, 4, height),      // RowsPerStrip
        (279, 4, 200),         // StripByteCounts
    ];
    let mut out = b"II*\0".to_vec();
    out.extend_from_slice(&8u32.to_le_bytes());
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    for (tag, kind, value) in entries {
        out.extend_from_slice(&tag.to_le_bytes());
        out.extend_from_slice(&kind.to_le_bytes());
        out.extend_from_slice(&1u32.to_le_bytes());
        out.extend_from_slice(&value.to_le_bytes());
    }
    out.extend_from_slice(&0u32.to_le_bytes());
    assert_eq!(out.len() as u32, data_offset);
    out.extend_from_slice(&[0; 200]);
    out
}

#[cfg(target_os = "linux")]
#[test]
fn a_forged_100000_squared_header_is_refused_by_the_memory_limit_before_allocating() {
    // 10^10 pixels: any whole-image path needs tens of GB, above the default `max-memory` (a
    // quarter of the physical memory, asserted below to be under 2.5 TB). Each run is held to a
    // 256 MiB data segment: an allocation of the image would fail with an allocation error, not
    // the memory limit's refusal.
    let physical = bumpbake::io::physical_memory().unwrap_or(0);
    assert!(physical < 10_000_000_000_000, "{physical}");
    let dir = temp_dir();
    let png = dir.path().join("forged.png");
    std::fs::write(&png, png_of(100_000, 100_000, 1, &[0; 200], &[])).unwrap();
    let tif = dir.path().join("forged.tif");
    std::fs::write(&tif, forged_tiff(100_000, 100_000)).unwrap();
    // Sanity: both headers say what the test claims, and the files are small.
    assert_eq!(
        bumpbake::io::read_image(&tif, &limits(16))
            .unwrap_err()
            .to_string(),
        format!(
            "{}: image is 100000 x 100000 = 10000000000 pixels, above the limit of 16 pixels \
             (raise `max-pixels`)",
            tif.display()
        )
    );
    let out = dir.path().join("out.png");
    let exr = dir.path().join("out.exr");
    let runs: [&[&str]; 6] = [
        &["check", s(&png)],
        &["decode", s(&png), "-o", s(&exr)],
        // density 2 takes the whole-image path, whatever the edge.
        &["height2normal", s(&png), "-o", s(&out), "--density", "2"],
        &["check", s(&tif)],
        &["convert", s(&tif), "-o", s(&out)],
        &["height2normal", s(&tif), "-o", s(&out)],
    ];
    for args in runs {
        let run = run_limited(256, args);
        let text = stderr(&run);
        assert_eq!(run.status.code(), Some(1), "{args:?}: {text}");
        assert!(text.contains("100000 x 100000"), "{args:?}: {text}");
        assert!(text.contains("raise --max-memory"), "{args:?}: {text}");
        assert!(!text.contains("memory allocation"), "{args:?}: {text}");
        assert!(text.contains("forged."), "{args:?}: {text}");
    }
    assert_eq!(files_in(dir.path()), ["forged.png", "forged.tif"]);
}

#[test]
fn the_whole_image_budget_is_the_decode_plus_the_file_as_documented() {
    // A 40 x 30 16-bit grey PNG read whole: its decoded samples (2 bytes) and their
    // native-endian copy (2 more) take 4 bytes a pixel, plus the file itself held in memory
    // (`Limits::check_whole`, `png_reader`). At exactly that budget it is read; one byte less,
    // refused with both figures.
    let dir = temp_dir();
    let path = dir.path().join("h.png");
    let image = OutputImage {
        width: 40,
        height: 30,
        channels: 1,
        samples: Samples::U16((0..1200).map(|i| (i * 37) as u16).collect()),
    };
    bumpbake::io::write_image(&image, &path).unwrap();
    let file = std::fs::metadata(&path).unwrap().len();
    let needed = 40 * 30 * 4 + file;
    let at = |max_memory| Limits {
        max_memory,
        ..Limits::default()
    };
    read_image(&path, &at(needed)).unwrap();
    let err = read_image(&path, &at(needed - 1)).unwrap_err();
    assert!(
        matches!(err, Error::OverMemory { needed: n, limit, .. } if n == u128::from(needed) && limit == needed - 1),
        "{err:?}"
    );
    let message = err.to_string();
    assert!(message.contains(&format!("{needed} bytes")), "{message}");
    assert!(message.contains("(raise `max-memory`)"), "{message}");
    assert!(
        message.starts_with(&format!("{}: ", path.display())),
        "{message}"
    );
}

/// The OpenEXR writer (its own ZIP blocks, compressed in parallel, or uncompressed lines, in
/// the `exr` crate's container): every channel count, sizes whose height is not a multiple of
/// the 16-line block nor of the 128-line group (and one of four groups, which the writer
/// pipelines: one written while the next is compressed and the one after filled), smooth
/// values (compressed blocks) and hashed bit patterns that deflate cannot shrink (blocks stored
/// raw): the `exr` crate's own reader gives back every f32 bit for bit, and the header says the
/// compression asked for and increasing line order.
#[test]
fn exr_writer_round_trips_every_bit_through_an_independent_reader() {
    use bumpbake::io::{ExrCompression, WriteOptions};
    use exr::prelude::*;
    let dir = temp_dir();
    let mut rng = Rng(0x5eed);
    for (channels, compression) in
        (1..=4usize).flat_map(|c| [(c, ExrCompression::Zip), (c, ExrCompression::None)])
    {
        for (w, h) in [(1, 1), (13, 7), (37, 150), (5, 500)] {
            for noisy in [false, true] {
                let n = w * h * channels;
                let values: Vec<f32> = (0..n)
                    .map(|i| {
                        if noisy {
                            // Any bits but NaN (NaN payloads need not survive a reader).
                            let v = f32::from_bits(rng.next() as u32);
                            if v.is_nan() {
                                -0.0
                            } else {
                                v
                            }
                        } else {
                            (i % 977) as f32 / 64.0 - 3.0
                        }
                    })
                    .collect();
                let path = dir
                    .path()
                    .join(format!("t{channels}-{w}x{h}-{noisy}-{compression}.exr"));
                let image = bumpbake::OutputImage {
                    width: w,
                    height: h,
                    channels,
                    samples: Samples::F32(values.clone()),
                };
                let write = WriteOptions {
                    exr_compression: compression,
                    ..WriteOptions::default()
                };
                bumpbake::io::write_image_with(&image, &path, &write).unwrap();
                let read = read_all_flat_layers_from_file(&path).unwrap();
                let layer = &read.layer_data[0];
                assert_eq!(layer.size, Vec2(w, h));
                let stored = match compression {
                    ExrCompression::Zip => Compression::ZIP16,
                    ExrCompression::None => Compression::Uncompressed,
                };
                assert_eq!(layer.encoding.compression, stored);
                assert_eq!(layer.encoding.line_order, LineOrder::Increasing);
                let names: &[&str] = match channels {
                    1 => &["Y"],
                    2 => &["R", "G"],
                    3 => &["R", "G", "B"],
                    _ => &["R", "G", "B", "A"],
                };
                for (c, name) in names.iter().enumerate() {
                    let channel = layer
                        .channel_data
                        .list
                        .iter()
                        .find(|ch| ch.name.to_string() == *name)
                        .unwrap_or_else(|| panic!("{}: no channel {name}", path.display()));
                    let FlatSamples::F32(got) = &channel.sample_data else {
                        panic!("{name} is not f32");
                    };
                    for (i, g) in got.iter().enumerate() {
                        let want = values[i * channels + c];
                        assert_eq!(
                            g.to_bits(),
                            want.to_bits(),
                            "{}: {name} texel {i}",
                            path.display()
                        );
                    }
                }
            }
        }
    }
}

/// A refused OpenEXR input names the whole need the first time: reading a one-part file checks
/// the decoder's own figures (the layer's chosen channels, one block, the file's bytes) before
/// the file is read, so a run given exactly that passes and one byte less is refused with the
/// same figure. (A 4-bytes-a-pixel floor checked first used to name a smaller need, and a run
/// given it was then refused with another figure: a hostile probe's finding.)
#[test]
fn an_openexr_refusal_names_the_need_that_then_passes() {
    let dir = temp_dir();
    let input = dir.path().join("n.exr");
    crate::util::run_ok(&["procedural", "sine", "--size", "96", "-o", s(&input)]);
    let out = dir.path().join("d.exr");
    let decode = |limit: &str| {
        crate::util::run(&["decode", s(&input), "-o", s(&out), "--max-memory", limit])
    };
    let need = |output: &std::process::Output| -> u64 {
        let err = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(1), "{err}");
        err.split("would need ")
            .nth(1)
            .and_then(|t| t.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no figure in: {err}"))
    };
    let first = need(&decode("1"));
    assert_eq!(need(&decode(&(first - 1).to_string())), first);
    let passed = decode(&first.to_string());
    assert!(
        passed.status.success(),
        "{}",
        String::from_utf8_lossy(&passed.stderr)
    );
}

/// An OpenEXR file whose layer cannot be read (no channel bumpbake takes) is still refused by
/// `max-memory` from its header, before the file is read: the layer's own check does not apply,
/// so the parts' 4-bytes-a-pixel floor does, and its message says so.
#[test]
fn an_unreadable_openexr_layer_is_still_bounded_before_the_file_is_read() {
    let dir = temp_dir();
    let input = dir.path().join("uv.exr");
    let (w, h) = (256, 256);
    // Hashed bits: deflate cannot shrink them, so the file is far longer than the header's
    // prefix and the bounded read applies.
    let noise = |salt: u32| -> Vec<f32> {
        (0..w * h)
            .map(|i| {
                let x = (i as u32 ^ salt).wrapping_mul(0x9e37_79b9).rotate_left(13);
                f32::from_bits((x & 0x007f_ffff) | 0x3f80_0000)
            })
            .collect()
    };
    let bytes = exr_bytes(w, h, vec![("U".into(), noise(1)), ("V".into(), noise(2))]);
    // Longer than the 64 KiB prefix read before the header is checked.
    assert!(bytes.len() > 64 << 10, "{} bytes", bytes.len());
    std::fs::write(&input, bytes).unwrap();
    let out = dir.path().join("d.exr");
    let refused = crate::util::run(&["decode", s(&input), "-o", s(&out), "--max-memory", "64K"]);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{err}");
    assert!(
        err.contains("4 bytes each") && err.contains("max-memory"),
        "{err}"
    );
}

/// A header of 5 x 2^31 rows (one more than PNG allows) streams in O(width) memory, so the
/// first refusal is the PNG writer's: it names the output and says why, with exit 1, and
/// leaves nothing. (A probe saw `invalid option: internal: a 5 x 2147483648 PNG`.)
#[test]
fn a_png_side_beyond_the_format_is_refused_naming_the_output() {
    let dir = temp_dir();
    let input = dir.path().join("tall.png");
    let mut png = grey_png(5, 1, &[7; 5], &[]);
    // The IHDR's height field: after the signature, length and type, and the 4-byte width.
    png[20..24].copy_from_slice(&(1u32 << 31).to_be_bytes());
    let crc = crc32(&png[12..29]);
    png[29..33].copy_from_slice(&crc.to_be_bytes());
    std::fs::write(&input, &png).unwrap();
    let output = dir.path().join("out.png");
    let out = crate::util::run(&[
        "height2normal",
        s(&input),
        "-o",
        s(&output),
        "--edge",
        "clamp",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("out.png") && err.contains("cannot be stored as PNG"),
        "{err}"
    );
    assert!(!err.contains("internal"), "{err}");
    assert_eq!(files_in(dir.path()), ["tall.png"]);
}

/// A report that cannot be printed (standard output on a full device) is an error of the run
/// with a message and exit 1, not a panic (exit 101): a probe's finding.
#[cfg(target_os = "linux")]
#[test]
fn a_full_standard_output_is_an_error_not_a_panic() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    std::fs::write(&input, grey_png(4, 4, &[9; 16], &[])).unwrap();
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let output = dir.path().join("n.png");
    let out = std::process::Command::new(crate::util::bin())
        .args(["height2normal", s(&input), "-o", s(&output), "--json"])
        .stdout(full)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("cannot write to standard output"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
