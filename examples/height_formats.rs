//! Rewrites a 16-bit grey PNG height map as a TIFF (16-bit grey, deflate with the horizontal
//! predictor, strips of 16 rows, or tiles of 256 x 256 uncompressed) and an OpenEXR file (one
//! half-float Y channel, ZIP, scan lines in increasing order): the inputs of
//! `scripts/bench-stream-inputs.sh`. The PNG is held whole (a benchmark input, not a tool).
//!
//!     cargo run --release --example height_formats -- SOURCE.png OUT.tif OUT.exr [tiles]

fn main() {
    use bumpbake::image::Samples;
    let args: Vec<String> = std::env::args().collect();
    let (source, tif, exr_path, tiled) = match &args[..] {
        [_, s, t, e] => (s, t, e, false),
        [_, s, t, e, k] if k == "tiles" => (s, t, e, true),
        _ => {
            eprintln!("usage: height_formats SOURCE.png OUT.tif OUT.exr [tiles]");
            std::process::exit(2);
        }
    };
    let image = bumpbake::io::read_image(source.as_ref(), &Default::default()).expect("read");
    let (width, height) = (image.width(), image.height());
    let Samples::U16(samples) = image.samples() else {
        panic!("a 16-bit grey PNG");
    };
    assert_eq!(image.channels(), 1, "a grey PNG");
    let file = std::fs::File::create(tif).expect("create");
    let mut out = std::io::BufWriter::new(file);
    if tiled {
        write_tiled(&mut out, width, height, samples, 256);
    } else {
        use tiff::encoder::{colortype::Gray16, Compression, Predictor, TiffEncoder};
        let mut encoder = TiffEncoder::new(&mut out)
            .expect("tiff")
            .with_compression(Compression::Deflate(Default::default()))
            .with_predictor(Predictor::Horizontal);
        let mut tiff_image = encoder
            .new_image::<Gray16>(width as u32, height as u32)
            .expect("image");
        tiff_image.rows_per_strip(16).expect("strips");
        tiff_image.write_data(samples).expect("write");
    }
    drop(out);
    use exr::prelude::*;
    let y: Vec<f16> = samples
        .iter()
        .map(|&s| f16::from_f32(f32::from(s) / 65535.0))
        .collect();
    let channels: SmallVec<[AnyChannel<FlatSamples>; 4]> =
        std::iter::once(AnyChannel::new("Y", FlatSamples::F16(y))).collect();
    let layer = Layer::new(
        (width, height),
        LayerAttributes::default(),
        Encoding {
            compression: Compression::ZIP16,
            blocks: Blocks::ScanLines,
            line_order: LineOrder::Increasing,
        },
        AnyChannels::sort(channels),
    );
    Image::from_layer(layer)
        .write()
        .to_file(exr_path)
        .expect("write the OpenEXR file");
}

/// A little-endian baseline TIFF in uncompressed `tile` x `tile` tiles (TIFF 6.0, section 15).
fn write_tiled(out: &mut impl std::io::Write, width: usize, height: usize, s: &[u16], tile: usize) {
    let (across, down) = (width.div_ceil(tile), height.div_ceil(tile));
    let count = across * down;
    let tile_bytes = tile * tile * 2;
    // Tags (sorted): width, length, bits, compression, photometric, samples, planar, tile
    // width, tile length, offsets, byte counts; the two arrays after the IFD, then the tiles.
    let entries = 11usize;
    let ifd_len = 2 + 12 * entries + 4;
    let offsets_at = 8 + ifd_len;
    let counts_at = offsets_at + 4 * count;
    let data_at = counts_at + 4 * count;
    let mut head = b"II*\0".to_vec();
    head.extend_from_slice(&8u32.to_le_bytes());
    head.extend_from_slice(&(entries as u16).to_le_bytes());
    let mut entry = |tag: u16, kind: u16, n: u32, value: u32| {
        head.extend_from_slice(&tag.to_le_bytes());
        head.extend_from_slice(&kind.to_le_bytes());
        head.extend_from_slice(&n.to_le_bytes());
        head.extend_from_slice(&value.to_le_bytes());
    };
    entry(256, 4, 1, width as u32);
    entry(257, 4, 1, height as u32);
    entry(258, 3, 1, 16);
    entry(259, 3, 1, 1);
    entry(262, 3, 1, 1);
    entry(277, 3, 1, 1);
    entry(284, 3, 1, 1);
    entry(322, 4, 1, tile as u32);
    entry(323, 4, 1, tile as u32);
    entry(324, 4, count as u32, offsets_at as u32);
    entry(325, 4, count as u32, counts_at as u32);
    head.extend_from_slice(&0u32.to_le_bytes());
    for k in 0..count {
        head.extend_from_slice(&((data_at + k * tile_bytes) as u32).to_le_bytes());
    }
    for _ in 0..count {
        head.extend_from_slice(&(tile_bytes as u32).to_le_bytes());
    }
    out.write_all(&head).expect("write");
    let mut buf = Vec::with_capacity(tile_bytes);
    for ty in 0..down {
        for tx in 0..across {
            buf.clear();
            for y in ty * tile..(ty + 1) * tile {
                for x in tx * tile..(tx + 1) * tile {
                    let v = if x < width && y < height {
                        s[y * width + x]
                    } else {
                        0
                    };
                    buf.extend_from_slice(&v.to_le_bytes());
                }
            }
            out.write_all(&buf).expect("write");
        }
    }
}
