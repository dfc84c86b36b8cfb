use super::*;
use std::path::PathBuf;

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn err_text<T: std::fmt::Debug>(r: Result<T>) -> String {
    r.expect_err("expected an error").to_string()
}

const YAML: &str = "image: map.pgm\nresolution: 0.5\norigin: [1.0, -2.0, 0.0]\nnegate: 0\n\
                    occupied_thresh: 0.65\nfree_thresh: 0.196\n";

/// A binary PGM of `w` x `h` from `rows` (top row first).
fn p5(w: usize, h: usize, pixels: &[u8]) -> Vec<u8> {
    let mut v = format!("P5\n# a comment\n{w} {h}\n255\n").into_bytes();
    v.extend_from_slice(pixels);
    v
}

fn meta() -> MapYaml {
    parse_map_yaml(YAML, Path::new("m.yaml")).unwrap()
}

#[test]
fn csv_with_and_without_header() {
    let p = Path::new("w.csv");
    let text = "# obstacles\nx, y, r\r\n1.5,2,0.5\n\n  # indented comment\n-3e0,4,0\n";
    let cs = parse_circles_csv(text, p).unwrap();
    assert_eq!(
        cs,
        vec![
            Circle {
                x: 1.5,
                y: 2.0,
                r: 0.5
            },
            Circle {
                x: -3.0,
                y: 4.0,
                r: 0.0
            }
        ]
    );
    assert_eq!(parse_circles_csv("1,2,3\n", p).unwrap().len(), 1);
    assert!(parse_circles_csv("", p).unwrap().is_empty());
    assert!(parse_circles_csv("X,Y,R\n", p).unwrap().is_empty());
}

#[test]
fn csv_bad_rows_name_their_line() {
    let p = Path::new("w.csv");
    for (text, needle) in [
        ("x,y,r\n1,2\n", "line 2: expected 3 fields"),
        ("1,2,3\n# c\n1,2,3,4\n", "line 3: expected 3 fields"),
        ("1,2,-0.1\n", "line 1: radius -0.1 is negative"),
        ("1,NaN,1\n", "line 1: y = `NaN`"),
        ("inf,1,1\n", "line 1: x = `inf`"),
        ("1,2,abc\n", "line 1: r = `abc`"),
        ("x,y,r\nx,y,r\n", "line 2"),
    ] {
        let e = err_text(parse_circles_csv(text, p));
        assert!(e.contains(needle), "{e:?} lacks {needle:?}");
        assert!(e.contains("w.csv"), "{e}");
    }
}

#[test]
fn csv_count_is_bounded() {
    let p = Path::new("w.csv");
    let mut text = String::from("x,y,r\n");
    for k in 0..MAX_CIRCLES {
        text.push_str(&format!("{k},0,1\n"));
    }
    assert_eq!(parse_circles_csv(&text, p).unwrap().len(), MAX_CIRCLES);
    text.push_str("1,1,1\n");
    let e = err_text(parse_circles_csv(&text, p));
    assert!(e.contains(&format!("line {}", MAX_CIRCLES + 2)), "{e}");
    assert!(e.contains("more than"), "{e}");
}

#[test]
fn load_dispatches_on_extension() {
    let dir = tempfile::tempdir().unwrap();
    let csv = write(dir.path(), "w.CSV", b"x,y,r\n1,2,0.5\n");
    match World::load(&csv).unwrap() {
        World::Circles(cs) => assert_eq!(cs.len(), 1),
        w => panic!("{w:?}"),
    }
    write(dir.path(), "map.pgm", &p5(2, 1, &[0, 254]));
    let yaml = write(dir.path(), "m.yml", YAML.as_bytes());
    let w = World::load(&yaml).unwrap();
    assert_eq!(w.bounds(), Some([1.0, -2.0, 2.0, -1.5]));
    assert!(matches!(w, World::Grid(_)));
    let txt = write(dir.path(), "w.txt", b"1,2,3");
    assert!(err_text(World::load(&txt)).contains("unknown world file type"));
    let missing = dir.path().join("nope.csv");
    assert!(matches!(World::load(&missing), Err(Error::Io { .. })));
    // An image the YAML names but that does not exist.
    let other = write(
        dir.path(),
        "o.yaml",
        YAML.replace("map.pgm", "gone.pgm").as_bytes(),
    );
    assert!(matches!(World::load(&other), Err(Error::Io { .. })));
}

#[test]
fn circles_world_bounds_costmap_and_hits() {
    let w = World::Circles(vec![
        Circle {
            x: 1.0,
            y: 0.0,
            r: 0.5,
        },
        Circle {
            x: -1.0,
            y: 2.0,
            r: 0.25,
        },
    ]);
    assert_eq!(w.bounds(), Some([-1.25, -0.5, 1.5, 2.25]));
    assert_eq!(World::Circles(vec![]).bounds(), None);
    let inf = InflationParams::default();
    let cm = w.local_costmap(-2.0, -2.0, 4.0, 0.05, &inf).unwrap();
    assert_eq!(cm.size(), (80, 80));
    assert!(cm.collides(1.0, 0.0) && !cm.collides(0.0, -1.0));
    assert!(w.local_costmap(0.0, 0.0, -1.0, 0.05, &inf).is_err());
    assert!(w.local_costmap(0.0, 0.0, 1e6, 1e-3, &inf).is_err());
    let r = RectFootprint::from_center(0.6, 0.3, 0.0);
    assert!(w.footprint_hits(&[0.3, 0.0, 0.0], &r));
    assert!(!w.footprint_hits(&[0.15, 0.0, 0.0], &r));
}

#[test]
fn yaml_keys_forms_and_errors() {
    let p = Path::new("m.yaml");
    let m = meta();
    assert_eq!(m.image, "map.pgm");
    assert_eq!(m.origin, [1.0, -2.0, 0.0]);
    assert_eq!(
        (m.resolution, m.negate, m.mode),
        (0.5, false, MapMode::Trinary)
    );
    // Quotes, comments, unknown keys with nested blocks, a block-sequence origin, bool negate.
    let alt = "---\n# saved by map_saver\nimage: \"my map#1.pgm\"  # the image\nmode: scale\n\
               resolution: 0.05\norigin:\n  - -10\n  - 2.5e1\n  - 0\nnegate: true\n\
               occupied_thresh: 0.65\nfree_thresh: 0.25\nextra:\n  nested: 1\n";
    let m = parse_map_yaml(alt, p).unwrap();
    assert_eq!(m.image, "my map#1.pgm");
    assert_eq!(m.origin, [-10.0, 25.0, 0.0]);
    assert!(m.negate);
    assert_eq!(m.mode, MapMode::Scale);
    for (text, needle) in [
        (YAML.replace("image: map.pgm\n", ""), "missing key `image`"),
        (YAML.replace("negate: 0\n", ""), "missing key `negate`"),
        (YAML.replace("0.5", "-1"), "resolution must be positive"),
        (
            YAML.replace("0.5", "abc"),
            "line 2: `resolution` must be a finite number",
        ),
        (YAML.replace(", 0.0]", "]"), "line 3: origin must hold 3"),
        (YAML.replace("[1.0, -2.0, 0.0]", "1.0"), "must be a list"),
        (
            YAML.replace(", 0.0]", ", 0.3]"),
            "origin yaw 0.3 is not supported",
        ),
        (
            YAML.replace("negate: 0", "negate: maybe"),
            "line 4: negate must be",
        ),
        (
            format!("{YAML}mode: fancy\n"),
            "line 7: mode must be trinary",
        ),
        (YAML.replace("0.196", "0.7"), "thresholds must satisfy"),
        (
            format!("{YAML}negate: 1\n"),
            "line 7: duplicate key `negate`",
        ),
        (
            format!("{YAML}just text\n"),
            "line 7: expected `key: value`",
        ),
        (
            YAML.replace("image: map.pgm", "image: ''"),
            "`image` key is empty",
        ),
        (format!("{YAML}  indented: 1\n"), "unexpected nested line"),
    ] {
        let e = err_text(parse_map_yaml(&text, p));
        assert!(e.contains(needle), "{e:?} lacks {needle:?}");
    }
}

#[test]
fn pgm_rows_are_flipped_and_thresholded() {
    // 3 x 2: top row black (occupied), grey 205 (unknown), white; bottom row free 254.
    let px = [0, 205, 255, 254, 254, 254];
    let path = Path::new("map.pgm");
    let opts = MapOptions::default();
    let g = decode_pgm(&p5(3, 2, &px), path, &meta(), &opts).unwrap();
    assert_eq!((g.width, g.height), (3, 2));
    // Row 0 of the grid is the bottom of the image.
    assert_eq!(g.occupied, vec![false, false, false, true, true, false]);
    assert_eq!((g.origin_x, g.origin_y, g.resolution), (1.0, -2.0, 0.5));
    // Unknown as free.
    let free = MapOptions {
        unknown_occupied: false,
        ..opts
    };
    let g = decode_pgm(&p5(3, 2, &px), path, &meta(), &free).unwrap();
    assert_eq!(g.occupied, vec![false, false, false, true, false, false]);
    // The same as ASCII P2 (comments and free layout allowed).
    let p2 = b"P2\n3 2 # size\n255\n0 205 255\n254\n254 254\n";
    assert_eq!(decode_pgm(p2, path, &meta(), &free).unwrap(), g);
    // Negate: white is occupied, black free.
    let mut neg = meta();
    neg.negate = true;
    let g = decode_pgm(&p5(3, 2, &px), path, &neg, &free).unwrap();
    assert_eq!(g.occupied, vec![true, true, true, false, true, true]);
}

#[test]
fn thresholds_follow_map_server() {
    // occupied_thresh 0.65, free_thresh 0.196; occ = 1 - v / 255: 0 -> 1 (occupied),
    // 254 -> 0.004 (free), 205 -> 0.196078 (unknown).
    let m = meta();
    assert_eq!(cell_value(0, 255, &m), 100);
    assert_eq!(cell_value(254, 255, &m), 0);
    assert_eq!(cell_value(205, 255, &m), -1);
    // occ = 0.65 exactly is not above the threshold; strictly above is.
    let mut t = m.clone();
    t.occupied_thresh = 1.0 - 89.0 / 255.0;
    assert_eq!(cell_value(89, 255, &t), -1);
    assert_eq!(cell_value(88, 255, &t), 100);
    // maxval scales the shade: 1 of maxval 1 is white.
    assert_eq!(cell_value(1, 1, &m), 0);
    assert_eq!(cell_value(0, 1, &m), 100);
    // Scale: a linear ramp between the thresholds.
    let mut s = m.clone();
    s.mode = MapMode::Scale;
    s.free_thresh = 0.25;
    s.occupied_thresh = 0.75;
    assert_eq!(cell_value(128, 255, &s), 50); // occ = 0.498 -> 49.6 -> 50
    assert_eq!(cell_value(0, 255, &s), 100);
    assert_eq!(cell_value(255, 255, &s), 0);
    // Raw: the value itself when in 0..=100, else unknown; negate ignored.
    let mut r = m.clone();
    r.mode = MapMode::Raw;
    r.negate = true;
    assert_eq!(cell_value(100, 255, &r), 100);
    assert_eq!(cell_value(37, 255, &r), 37);
    assert_eq!(cell_value(101, 255, &r), -1);
    // Scale cells count as occupied only from the lethal threshold.
    let img = p5(3, 1, &[128, 0, 255]);
    let p = Path::new("m.pgm");
    let g = decode_pgm(&img, p, &s, &MapOptions::default()).unwrap();
    assert_eq!(g.occupied, vec![false, true, false]);
    let half = MapOptions {
        lethal_threshold: 50,
        ..MapOptions::default()
    };
    let g = decode_pgm(&img, p, &s, &half).unwrap();
    assert_eq!(g.occupied, vec![true, true, false]);
    let bad = MapOptions {
        lethal_threshold: 0,
        ..MapOptions::default()
    };
    assert!(bad.validate().is_err());
}

#[test]
fn pgm_rejects_bad_images() {
    let m = meta();
    let o = MapOptions::default();
    let p = Path::new("m.pgm");
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (p5(3, 2, &[0, 0, 0, 0, 0]), "truncated PGM: 5 of 6"),
        (p5(2, 1, &[0, 0, 7]), "1 bytes after the 2 pixels"),
        (b"P2\n2 2\n255\n1 2 3\n".to_vec(), "pixel 3 of 4"),
        (
            b"P2\n2 1\n255\n1 2 3\n".to_vec(),
            "data after the 2 P2 pixels",
        ),
        (b"P2\n2 1\n100\n1 200\n".to_vec(), "is 200 > maxval 100"),
        (b"P6\n1 1\n255\n\0\0\0".to_vec(), "not a PGM image"),
        (b"\x89PNG".to_vec(), "not a PGM image"),
        (b"P5\n10000 10001\n255\n\0".to_vec(), "10000 x 10001 pixels"),
        (b"P5\n999999999 999999999\n255\n".to_vec(), "at most"),
        (b"P5\n9999999999 1\n255\n".to_vec(), "bad width"),
        (b"P5\n0 5\n255\n".to_vec(), "0 x 5 pixels"),
        (b"P5\n2 2\n65535\n".to_vec(), "only 8-bit PGM"),
        (b"P5\n2 2\n".to_vec(), "missing or bad maxval"),
        (b"P5\n2 2\n255".to_vec(), "no whitespace after maxval"),
    ];
    for (bytes, needle) in cases {
        let e = err_text(decode_pgm(&bytes, p, &m, &o));
        assert!(e.contains(needle), "{e:?} lacks {needle:?}");
    }
    // maxval < 255: pixel bytes above it are errors in P5 too.
    let mut img = b"P5\n2 1\n15\n".to_vec();
    img.extend_from_slice(&[15, 16]);
    assert!(err_text(decode_pgm(&img, p, &m, &o)).contains("is 16 > maxval 15"));
}

#[test]
fn load_map_yaml_resolves_the_image_beside_the_yaml() {
    let dir = tempfile::tempdir().unwrap();
    let sub = dir.path().join("maps");
    std::fs::create_dir(&sub).unwrap();
    write(&sub, "map.pgm", &p5(2, 2, &[0, 254, 254, 254]));
    let y = write(&sub, "m.yaml", YAML.as_bytes());
    let g = load_map_yaml(&y, &MapOptions::default()).unwrap();
    assert_eq!(g.grid.occupied, vec![false, false, true, false]);
    assert_eq!(g.bounds(), [1.0, -2.0, 2.0, -1.0]);
    // An absolute image path stands as it is.
    let abs = sub.join("map.pgm");
    let y2 = write(
        dir.path(),
        "abs.yaml",
        YAML.replace("map.pgm", abs.to_str().unwrap()).as_bytes(),
    );
    assert_eq!(load_map_yaml(&y2, &MapOptions::default()).unwrap(), g);
    // Truncated image data.
    write(&sub, "map.pgm", &p5(2, 2, &[0, 254]));
    assert!(err_text(load_map_yaml(&y, &MapOptions::default())).contains("truncated"));
}

/// A 40 x 30 map at 0.1 m with a vertical wall at columns 20..22 and a block at the corner.
fn walled() -> GridMap {
    let mut g = OccupancyGrid::free(-1.0, -0.5, 0.1, 40, 30);
    for j in 0..30 {
        for i in 20..22 {
            g.occupied[j * 40 + i] = true;
        }
    }
    g.occupied[0] = true;
    GridMap::new(g, OutsidePolicy::Lethal).unwrap()
}

#[test]
fn local_window_matches_the_whole_map() {
    let map = walled();
    let inf = InflationParams {
        outside_cost: 0.0,
        ..InflationParams::default()
    };
    let whole = Costmap::from_occupancy(&map.grid, &inf).unwrap();
    // The window snaps outward to cells x in [-0.3, 0.9], y in [0.3, 1.5]; it ends 0.1 m
    // short of the wall at x = 1, whose inflation still shows.
    let win = map.local_costmap(&[], -0.25, 0.35, 1.1, &inf).unwrap();
    assert_eq!(win.size(), (12, 12));
    assert_eq!(win.resolution(), 0.1);
    let mut inflated = 0;
    for b in 0..12 {
        for a in 0..12 {
            let (x, y) = (-0.3 + (a as f64 + 0.5) * 0.1, 0.3 + (b as f64 + 0.5) * 0.1);
            let (c, w) = (
                whole.cost_at(x as f32, y as f32),
                win.cost_at(x as f32, y as f32),
            );
            assert_eq!(c, w, "cell at {x}, {y}");
            inflated += (w > 0.0) as usize;
        }
    }
    assert!(inflated > 0, "the wall's inflation reaches into the window");
    // Beyond the window the inflation's outside cost answers.
    assert_eq!(win.cost_at(1.5, 0.5), 0.0);
    // Circles are rasterised in.
    let c = [Circle {
        x: 0.3,
        y: 0.8,
        r: 0.15,
    }];
    let win = map.local_costmap(&c, -0.25, 0.35, 1.1, &inf).unwrap();
    assert!(win.collides(0.3, 0.8));
    assert!(map.local_costmap(&[], f64::NAN, 0.0, 1.0, &inf).is_err());
    assert!(map.local_costmap(&[], 0.0, 0.0, 0.0, &inf).is_err());
    assert!(map.local_costmap(&[], 1e300, 0.0, 1.0, &inf).is_err());
    assert!(map.local_costmap(&[], 0.0, 0.0, 1e5, &inf).is_err());
}

#[test]
fn window_beyond_the_map_follows_the_outside_policy() {
    let inf = InflationParams {
        outside_cost: 0.0,
        ..InflationParams::default()
    };
    // Window straddling the map's left edge at x = -1 (the corner cell is occupied).
    let (x0, y0) = (-2.0, 1.0);
    let lethal = walled();
    let cm = lethal.local_costmap(&[], x0, y0, 1.6, &inf).unwrap();
    assert!(cm.collides(-1.3, 1.5), "beyond the edge is an obstacle");
    assert!(
        cm.collides(-0.85, 1.5),
        "inside the robot radius of the edge"
    );
    let c = cm.cost_at(-0.75, 1.5);
    assert!(c > 0.0 && c < 1.0, "inflated near the edge: {c}");
    let free = GridMap {
        outside: OutsidePolicy::Free,
        ..walled()
    };
    let cm = free.local_costmap(&[], x0, y0, 1.6, &inf).unwrap();
    assert_eq!(cm.cost_at(-1.3, 1.5), 0.0);
    assert_eq!(cm.cost_at(-0.75, 1.5), 0.0);
    let half = GridMap {
        outside: OutsidePolicy::Cost(0.5),
        ..walled()
    };
    let cm = half.local_costmap(&[], x0, y0, 1.6, &inf).unwrap();
    assert_eq!(cm.cost_at(-1.3, 1.5), 0.5);
    assert_eq!(cm.cost_at(-0.75, 1.5), 0.0);
    // The padded copy the SIMD kernels read follows the raised cells beyond the map.
    let (w, h) = cm.size();
    let (cells, padded) = (cm.cells(), cm.padded_cells());
    assert_eq!(padded.len(), (w + 2) * (h + 2));
    for iy in 0..h + 2 {
        for ix in 0..w + 2 {
            let want = if (1..=w).contains(&ix) && (1..=h).contains(&iy) {
                cells[(iy - 1) * w + ix - 1]
            } else {
                cm.outside_cost()
            };
            assert_eq!(padded[iy * (w + 2) + ix], want, "padded cell ({ix}, {iy})");
        }
    }
    assert!(cells.contains(&0.5), "some window cells lie beyond the map");
    // Collisions: leaving the map hits only when the outside is lethal.
    let r = RectFootprint::from_center(0.5, 0.3, 0.0);
    assert!(lethal.footprint_hits(&[-0.9, 1.5, 0.0], &r));
    assert!(!free.footprint_hits(&[-0.9, 1.5, 0.0], &r));
    assert!(!half.footprint_hits(&[-0.9, 1.5, 0.0], &r));
    assert!(
        free.footprint_hits(&[0.8, 1.5, 0.0], &r),
        "the wall at x = 1"
    );
    assert!(!free.footprint_hits(&[0.7, 1.5, 0.0], &r));
    assert!(GridMap::new(walled().grid, OutsidePolicy::Cost(2.0)).is_err());
}
