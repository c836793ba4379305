//! The ParaView recipe of the README works: the default scene's output (`capflow run` without a
//! case, cut to t = 0.2 s) rendered by `scripts/render_fields.py` under `xvfb-run` with
//! `pvpython` gives a PNG that shows the scene — not a blank or black image, but the channel
//! coloured by |velocity|, fastest in the throat, with the membrane drawn in black near the
//! inlet. Needs `scripts/setup.sh --test` (paraview python3-paraview xvfb xauth libgl1-mesa-dri).

mod common;
use common::*;
use std::path::Path;
use std::process::{Command, Stdio};

const WIDTH: usize = 1600;
const HEIGHT: usize = 700;

/// An RGB image, row by row.
struct Image {
    width: usize,
    height: usize,
    rgb: Vec<[u8; 3]>,
}

impl Image {
    fn read(path: &Path) -> Image {
        let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
        decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = decoder.read_info().expect("PNG header");
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).expect("PNG data");
        let channels = match info.color_type {
            png::ColorType::Rgb => 3,
            png::ColorType::Rgba => 4,
            png::ColorType::Grayscale => 1,
            png::ColorType::GrayscaleAlpha => 2,
            other => panic!("unexpected PNG colour type {other:?}"),
        };
        let (width, height) = (info.width as usize, info.height as usize);
        let mut rgb = Vec::with_capacity(width * height);
        for y in 0..height {
            let row = &buf[y * info.line_size..];
            for x in 0..width {
                let p = &row[x * channels..];
                rgb.push(if channels >= 3 { [p[0], p[1], p[2]] } else { [p[0]; 3] });
            }
        }
        Image { width, height, rgb }
    }

    fn at(&self, x: usize, y: usize) -> [u8; 3] {
        self.rgb[y * self.width + x]
    }
}

/// The background is white; anything else is drawn.
fn drawn(p: [u8; 3]) -> bool {
    p.iter().any(|&c| c < 245)
}

/// The membrane (and the scalar bar's text) is black; viridis never is (its darkest colour
/// is (68, 1, 84)).
fn black(p: [u8; 3]) -> bool {
    p.iter().all(|&c| c < 40)
}

/// Brightness, for "fastest": viridis runs from dark purple (slow) to yellow (fast).
fn luma(p: [u8; 3]) -> f64 {
    0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64
}

fn need(tool: &str) {
    let found = Command::new("sh").args(["-c", &format!("command -v {tool}")]).stdout(Stdio::null()).status();
    assert!(
        found.is_ok_and(|s| s.success()),
        "{tool} not found: run scripts/setup.sh --test (installs paraview python3-paraview xvfb xauth libgl1-mesa-dri)"
    );
}

#[test]
fn paraview_renders_the_default_scene() {
    need("pvpython");
    need("xvfb-run");
    let out = out_dir("render_default");
    let o = out.display().to_string();
    // the default scene: no case file
    run_ok(1, &["run", "--out", &o, "--set", "time.t_end=0.2"]);
    let s = summary(&out);
    assert_eq!(s["scene"], "constricted_channel");
    assert_eq!(s["steps"], 200);

    let png_path = out.join("render.png");
    let script = root().join("scripts").join("render_fields.py");
    let mut cmd = session_command("xvfb-run");
    cmd.args(["-a", "-s", "-screen 0 1024x768x24", "pvpython"])
        .arg(&script)
        .arg(&out)
        .arg("--png")
        .arg(&png_path)
        .arg("--size")
        .arg(format!("{WIDTH}x{HEIGHT}"))
        .env("HDF5_USE_FILE_LOCKING", "FALSE")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // xvfb-run starts an X server: the guard kills it and pvpython on every path
    let r = Guarded::spawn(&mut cmd).wait_with_output();
    let stdout = String::from_utf8_lossy(&r.stdout);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "render_fields.py failed ({:?})\nstdout:\n{stdout}\nstderr:\n{stderr}", r.status.code());
    // the last of the three snapshots (t = 0, 0.1, 0.2 s at fields_every = 100), one fluid
    // grid and the membrane
    assert!(stdout.contains("time 0.2 (last of 3), 1 fluid grid(s), membrane: yes"), "stdout:\n{stdout}");

    let img = Image::read(&png_path);
    assert_eq!((img.width, img.height), (WIDTH, HEIGHT));

    // not blank: the pixel values vary
    let n = img.rgb.len() as f64;
    let mean = img.rgb.iter().map(|&p| luma(p)).sum::<f64>() / n;
    let var = img.rgb.iter().map(|&p| (luma(p) - mean).powi(2)).sum::<f64>() / n;
    eprintln!("mean brightness {mean:.1}, variance {var:.1}");
    assert!(var > 100.0, "the image is (nearly) uniform: variance {var}");

    // the domain: the drawn region connected to the throat, by flood fill (the camera is
    // centred on the domain's box, so the throat is on the middle column, at or just below the
    // middle row; the scalar bar is apart from the domain)
    let mut region = vec![false; img.rgb.len()];
    let cx = img.width / 2;
    let cy = (img.height / 2..img.height)
        .find(|&y| drawn(img.at(cx, y)))
        .expect("nothing drawn below the centre of the image");
    let centre = (cx, cy);
    let mut stack = vec![centre];
    region[centre.1 * img.width + centre.0] = true;
    while let Some((x, y)) = stack.pop() {
        let next = [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)];
        for (u, v) in next {
            if u < img.width && v < img.height && !region[v * img.width + u] && drawn(img.at(u, v)) {
                region[v * img.width + u] = true;
                stack.push((u, v));
            }
        }
    }
    let inside = |x: usize, y: usize| region[y * img.width + x];
    let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
    let mut filled = 0usize;
    for y in 0..img.height {
        for x in 0..img.width {
            if inside(x, y) {
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
                filled += 1;
            }
        }
    }
    let (w, h) = ((x1 - x0 + 1) as f64, (y1 - y0 + 1) as f64);
    eprintln!("domain box x {x0}..{x1}, y {y0}..{y1} ({w} × {h} px)");
    // the channel is L × Hs = 4.5 mm × 0.5 mm: aspect 9
    assert!((w / h - 9.0).abs() < 0.5, "domain box aspect {} (L/Hs = 9)", w / h);
    assert!(w > 0.5 * img.width as f64, "domain too small in the image: {w} px");
    // the constricted channel fills (1 + β)/2 = 0.715 of its bounding box
    let fill = filled as f64 / (w * h);
    eprintln!("fill fraction {fill:.3} ((1 + β)/2 = 0.715)");
    assert!((fill - 0.715).abs() < 0.03, "fill fraction {fill}");

    // fastest in the throat: the brightest pixel of the fluid lies within the middle 20% of
    // the channel (the throat at x = L/2, where the centreline speed is 1.5/β V̄)
    let (mut best, mut bx) = (-1.0, 0);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let p = img.at(x, y);
            if inside(x, y) && !black(p) && luma(p) > best {
                best = luma(p);
                bx = x;
            }
        }
    }
    let at = (bx - x0) as f64 / w;
    eprintln!("brightest fluid pixel at x/L = {at:.3} (luma {best:.0})");
    assert!((at - 0.5).abs() < 0.1, "fastest flow drawn at x/L = {at}, not in the throat");
    // the throat's centreline is fast, the wall slow: bright against dark purple
    assert!(best > 150.0, "no bright (fast) colour: {best}");

    // the membrane: a black polyline in the left part of the channel (centre at 0.45 mm,
    // radius 0.35 mm at t = 0; at t = 0.2 s its front is still short of x = L/3)
    let mut membrane = 0usize;
    let mut mx = (usize::MAX, 0usize);
    for y in y0..=y1 {
        for x in x0..=x1 {
            if inside(x, y) && black(img.at(x, y)) {
                membrane += 1;
                mx = (mx.0.min(x), mx.1.max(x));
            }
        }
    }
    let (m0, m1) = ((mx.0 - x0) as f64 / w, (mx.1 - x0) as f64 / w);
    eprintln!("membrane: {membrane} black pixels over x/L = {m0:.3}..{m1:.3}");
    // half a circle of radius 0.35 mm ≈ 1.1 mm of line, 3 px wide, at ~270 px/mm
    assert!(membrane > 300, "membrane not drawn: {membrane} black pixels");
    assert!(m0 > 0.0 && m1 < 1.0 / 3.0, "membrane drawn at x/L = {m0}..{m1}");
}
