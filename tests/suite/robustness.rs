//! No input makes the decoders panic: random bytes, and every truncation and many corruptions of
//! valid files, come back as `Ok` or as an error naming the file.

use std::path::Path;

use bumpbake::image::{OutputImage, Samples};
use bumpbake::io::{decode_image, read_height, HeightChannel, Limits};
use proptest::prelude::*;

fn valid_file(ext: &str) -> Vec<u8> {
    let image = OutputImage {
        width: 7,
        height: 5,
        channels: 3,
        samples: match ext {
            "exr" => Samples::F32((0..105).map(|i| i as f32 / 105.0).collect()),
            _ => Samples::U16((0..105).map(|i| i * 600).collect()),
        },
    };
    bumpbake::io::encode_image(&image, Path::new(&format!("x.{ext}"))).unwrap()
}

/// Both readers: the in-memory decoder, and `read_height` on a file (the streamed PNG path that
/// `height2normal` uses).
fn decodes_or_names_the_file(bytes: &[u8], name: &str) {
    let limits = Limits {
        max_pixels: 1 << 20,
    };
    if let Err(err) = decode_image(bytes, Path::new(name), &limits) {
        assert!(err.to_string().contains(name), "{err}");
    }
    let dir = crate::util::temp_dir();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    if let Err(err) = read_height(&path, HeightChannel::Luma, &limits) {
        assert!(err.to_string().contains(name), "{err}");
    }
}

#[test]
fn every_truncation_of_valid_files_is_handled() {
    for ext in ["png", "tif", "exr"] {
        let bytes = valid_file(ext);
        assert!(decode_image(&bytes, Path::new(&format!("ok.{ext}")), &Limits::default()).is_ok());
        for len in 0..bytes.len() {
            decodes_or_names_the_file(&bytes[..len], &format!("cut.{ext}"));
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512), ext in 0usize..5) {
        let name = ["a.png", "a.tga", "a.tif", "a.jpg", "a.exr"][ext];
        decodes_or_names_the_file(&bytes, name);
    }

    #[test]
    fn corrupted_files_never_panic(flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8), ext in 0usize..3) {
        let ext = ["png", "tif", "exr"][ext];
        let mut bytes = valid_file(ext);
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        decodes_or_names_the_file(&bytes, &format!("bad.{ext}"));
    }
}
