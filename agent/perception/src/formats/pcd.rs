//! PCD v0.5-0.7 (PCL's format): `ascii`, `binary` and `binary_compressed` (LZF, one column
//! per field). Fields x y z (F4 or F8) are required; rgb/rgba (4 bytes, packed 0x00RRGGBB)
//! are kept as colour; other fields are skipped.

use super::{lzf, split_header, CloudFile, FormatError};
use legi_core::{PointCloud, Pose};

#[derive(Debug, Clone)]
struct Field {
    name: String,
    size: usize,
    kind: char,
    count: usize,
    /// Byte offset of the field in a packed point record.
    offset: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Ascii,
    Binary,
    Compressed,
}

struct Header {
    fields: Vec<Field>,
    width: u32,
    height: u32,
    points: usize,
    viewpoint: Option<Pose>,
    encoding: Encoding,
    point_size: usize,
}

fn bad(line: usize, why: impl Into<String>) -> FormatError {
    FormatError::BadHeader { line, why: why.into() }
}

fn parse_header(lines: &[(usize, &str)]) -> Result<Header, FormatError> {
    let mut names: Option<Vec<String>> = None;
    let mut sizes: Option<Vec<usize>> = None;
    let mut kinds: Option<Vec<char>> = None;
    let mut counts: Option<Vec<usize>> = None;
    let (mut width, mut height, mut points) = (None, None, None);
    let mut viewpoint = None;
    let mut encoding = None;
    for &(n, line) in lines {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let key = it.next().unwrap_or("");
        let rest: Vec<&str> = it.collect();
        let nums = |what: &str| -> Result<Vec<usize>, FormatError> {
            rest.iter()
                .map(|t| t.parse::<usize>().map_err(|_| bad(n, format!("{what}: {t:?} is not a count"))))
                .collect()
        };
        let one = |what: &str| -> Result<u64, FormatError> {
            match rest.as_slice() {
                [t] => t.parse::<u64>().map_err(|_| bad(n, format!("{what}: {t:?} is not a number"))),
                _ => Err(bad(n, format!("{what} needs one value"))),
            }
        };
        match key {
            "VERSION" => {}
            "FIELDS" | "COLUMNS" => names = Some(rest.iter().map(|s| s.to_string()).collect()),
            "SIZE" => sizes = Some(nums("SIZE")?),
            "TYPE" => {
                let k: Result<Vec<char>, _> = rest
                    .iter()
                    .map(|t| match *t {
                        "F" => Ok('F'),
                        "U" => Ok('U'),
                        "I" => Ok('I'),
                        _ => Err(bad(n, format!("TYPE {t:?} is not F, U or I"))),
                    })
                    .collect();
                kinds = Some(k?);
            }
            "COUNT" => counts = Some(nums("COUNT")?),
            "WIDTH" => width = Some(one("WIDTH")?),
            "HEIGHT" => height = Some(one("HEIGHT")?),
            "POINTS" => points = Some(one("POINTS")?),
            "VIEWPOINT" => {
                let v: Result<Vec<f64>, _> = rest.iter().map(|t| t.parse::<f64>()).collect();
                match v {
                    Ok(v) if v.len() == 7 && v.iter().all(|x| x.is_finite()) => {
                        let pose = Pose::new([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]]);
                        if pose.is_valid() && pose != Pose::IDENTITY {
                            viewpoint = Some(pose);
                        }
                    }
                    _ => return Err(bad(n, "VIEWPOINT needs 7 finite numbers: tx ty tz qw qx qy qz")),
                }
            }
            "DATA" => {
                encoding = Some(match rest.first().copied() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary") => Encoding::Binary,
                    Some("binary_compressed") => Encoding::Compressed,
                    other => return Err(FormatError::Unsupported(format!("DATA {}", other.unwrap_or("(none)")))),
                })
            }
            other => return Err(bad(n, format!("unknown header key {other:?}"))),
        }
    }
    let names = names.ok_or(FormatError::MissingHeader("FIELDS"))?;
    let sizes = sizes.ok_or(FormatError::MissingHeader("SIZE"))?;
    let kinds = kinds.ok_or(FormatError::MissingHeader("TYPE"))?;
    let counts = counts.unwrap_or_else(|| vec![1; names.len()]);
    if sizes.len() != names.len() || kinds.len() != names.len() || counts.len() != names.len() {
        return Err(FormatError::Inconsistent(format!(
            "{} FIELDS but {} SIZE, {} TYPE, {} COUNT",
            names.len(),
            sizes.len(),
            kinds.len(),
            counts.len()
        )));
    }
    let width = width.ok_or(FormatError::MissingHeader("WIDTH"))?;
    let height = height.unwrap_or(1);
    let wh = width.checked_mul(height).ok_or_else(|| FormatError::Inconsistent("WIDTH x HEIGHT overflows".into()))?;
    let points = points.unwrap_or(wh);
    if points != wh {
        return Err(FormatError::Inconsistent(format!("POINTS {points} != WIDTH {width} x HEIGHT {height}")));
    }
    let (width, height) = match (u32::try_from(width), u32::try_from(height), usize::try_from(points)) {
        (Ok(w), Ok(h), Ok(_)) if points <= u64::from(u32::MAX) => (w, h),
        _ => return Err(FormatError::Unsupported(format!("{points} points"))),
    };
    let mut fields = Vec::with_capacity(names.len());
    let mut offset = 0usize;
    for i in 0..names.len() {
        let (size, kind, count) = (sizes[i], kinds[i], counts[i]);
        if !matches!(size, 1 | 2 | 4 | 8) || count == 0 || count > 1 << 16 {
            return Err(FormatError::Inconsistent(format!("field {}: SIZE {size}, COUNT {count}", names[i])));
        }
        fields.push(Field { name: names[i].clone(), size, kind, count, offset });
        offset += size * count;
    }
    let encoding = encoding.ok_or(FormatError::MissingHeader("DATA"))?;
    Ok(Header { fields, width, height, points: points as usize, viewpoint, encoding, point_size: offset })
}

/// Where x, y, z and the colour live.
struct Layout {
    xyz: [usize; 3],
    colour: Option<usize>,
}

fn layout(h: &Header) -> Result<Layout, FormatError> {
    let find = |name: &'static str| -> Result<usize, FormatError> {
        let i = h.fields.iter().position(|f| f.name == name).ok_or(FormatError::MissingField(name))?;
        let f = &h.fields[i];
        if f.kind != 'F' || !(f.size == 4 || f.size == 8) {
            return Err(FormatError::Unsupported(format!("field {name} of TYPE {} SIZE {}", f.kind, f.size)));
        }
        Ok(i)
    };
    let xyz = [find("x")?, find("y")?, find("z")?];
    let colour = h.fields.iter().position(|f| (f.name == "rgb" || f.name == "rgba") && f.size == 4);
    Ok(Layout { xyz, colour })
}

#[inline]
fn read_float(b: &[u8], size: usize) -> f32 {
    if size == 4 {
        f32::from_le_bytes([b[0], b[1], b[2], b[3]])
    } else {
        f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32
    }
}

#[inline]
fn unpack_rgb(bits: u32) -> [u8; 3] {
    [(bits >> 16) as u8, (bits >> 8) as u8, bits as u8]
}

/// Parses a PCD file.
pub fn parse(bytes: &[u8]) -> Result<CloudFile, FormatError> {
    let (lines, data_start) = split_header(bytes, "DATA", 1000)?;
    let h = parse_header(&lines)?;
    let lay = layout(&h)?;
    let data = &bytes[data_start..];
    let n = h.points;
    let mut pts = Vec::new();
    let mut colours: Option<Vec<[u8; 3]>> = lay.colour.map(|_| Vec::new());
    match h.encoding {
        Encoding::Binary => {
            let needed = n as u64 * h.point_size as u64;
            if (data.len() as u64) < needed {
                return Err(FormatError::Truncated { needed, have: data.len() as u64 });
            }
            pts.reserve(n);
            for rec in data.chunks_exact(h.point_size.max(1)).take(n) {
                let p = lay.xyz.map(|i| {
                    let f = &h.fields[i];
                    read_float(&rec[f.offset..], f.size)
                });
                pts.push(p);
                if let (Some(c), Some(ci)) = (colours.as_mut(), lay.colour) {
                    let o = h.fields[ci].offset;
                    c.push(unpack_rgb(u32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]])));
                }
            }
            if h.point_size == 0 && n > 0 {
                return Err(FormatError::Inconsistent("zero-sized points".into()));
            }
        }
        Encoding::Compressed => {
            let word = |i: usize| -> Result<usize, FormatError> {
                let b = data
                    .get(i..i + 4)
                    .ok_or(FormatError::Truncated { needed: (i + 4) as u64, have: data.len() as u64 })?;
                Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
            };
            let (csize, usize_) = (word(0)?, word(4)?);
            let needed = n as u64 * h.point_size as u64;
            if usize_ as u64 != needed {
                return Err(FormatError::Inconsistent(format!(
                    "uncompressed size {usize_} != {n} points x {} bytes",
                    h.point_size
                )));
            }
            let comp = data
                .get(8..8 + csize)
                .ok_or(FormatError::Truncated { needed: 8 + csize as u64, have: data.len() as u64 })?;
            // LZF expands at most ~132x (a 2-byte reference gives up to 264 bytes): a bigger
            // claim is corrupt, and must not make us allocate it.
            if usize_ > csize.saturating_mul(140).saturating_add(64) {
                return Err(FormatError::Compression(format!("{csize} bytes cannot expand to {usize_}")));
            }
            let mut raw = Vec::new();
            lzf::decompress(comp, usize_, &mut raw)?;
            // Column-major: field f's values for all points start at n * offset(f).
            pts.reserve(n);
            let col = |i: usize| -> (usize, usize) {
                let f = &h.fields[i];
                (n * f.offset, f.size * f.count)
            };
            let [(bx, sx), (by, sy), (bz, sz)] = lay.xyz.map(col);
            let [fx, fy, fz] = lay.xyz.map(|i| h.fields[i].size);
            for k in 0..n {
                pts.push([
                    read_float(&raw[bx + k * sx..], fx),
                    read_float(&raw[by + k * sy..], fy),
                    read_float(&raw[bz + k * sz..], fz),
                ]);
            }
            if let (Some(c), Some(ci)) = (colours.as_mut(), lay.colour) {
                let (b, s) = col(ci);
                c.extend((0..n).map(|k| {
                    let o = b + k * s;
                    unpack_rgb(u32::from_le_bytes([raw[o], raw[o + 1], raw[o + 2], raw[o + 3]]))
                }));
            }
        }
        Encoding::Ascii => {
            let text = std::str::from_utf8(data)
                .map_err(|_| FormatError::BadData { point: 0, why: "ascii data is not text".into() })?;
            let tokens_per_point: usize = h.fields.iter().map(|f| f.count).sum();
            // Token index of each needed value within a point's line.
            let tok = |i: usize| h.fields[..i].iter().map(|f| f.count).sum::<usize>();
            let [tx, ty, tz] = lay.xyz.map(tok);
            let tc = lay.colour.map(tok);
            pts.reserve(n.min(data.len()));
            let mut lines = text.lines().filter(|l| !l.trim().is_empty());
            for k in 0..n {
                let line = lines.next().ok_or(FormatError::Truncated { needed: n as u64, have: k as u64 })?;
                let toks: Vec<&str> = line.split_whitespace().collect();
                if toks.len() < tokens_per_point {
                    return Err(FormatError::BadData {
                        point: k,
                        why: format!("{} values, need {tokens_per_point}", toks.len()),
                    });
                }
                let num = |t: usize| -> Result<f32, FormatError> {
                    toks[t]
                        .parse::<f64>()
                        .map(|v| v as f32)
                        .map_err(|_| FormatError::BadData { point: k, why: format!("{:?} is not a number", toks[t]) })
                };
                pts.push([num(tx)?, num(ty)?, num(tz)?]);
                if let (Some(c), Some(t), Some(ci)) = (colours.as_mut(), tc, lay.colour) {
                    let bits = if h.fields[ci].kind == 'F' {
                        num(t)?.to_bits()
                    } else {
                        toks[t]
                            .parse::<u32>()
                            .map_err(|_| FormatError::BadData { point: k, why: "bad colour".into() })?
                    };
                    c.push(unpack_rgb(bits));
                }
            }
        }
    }
    let cloud = if h.height > 1 {
        PointCloud::organised(h.width, h.height, pts).map_err(|e| FormatError::Inconsistent(e.to_string()))?
    } else {
        PointCloud::unorganised(pts)
    };
    Ok(CloudFile { cloud, colours, viewpoint: h.viewpoint })
}

/// Writes an unorganised or organised cloud as PCD `binary` (x y z float32); for tests and
/// tools that need a file.
pub fn write_binary(cloud: &PointCloud, viewpoint: Option<&Pose>) -> Vec<u8> {
    let vp = viewpoint.copied().unwrap_or(Pose::IDENTITY);
    let [tx, ty, tz] = vp.translation;
    let [w, x, y, z] = vp.rotation;
    let mut out = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {}\nHEIGHT {}\nVIEWPOINT {tx} {ty} {tz} {w} {x} {y} {z}\nPOINTS {}\nDATA binary\n",
        cloud.width,
        cloud.height,
        cloud.points.len()
    )
    .into_bytes();
    for p in &cloud.points {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const ASCII: &str = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3 16711680\nnan 0.5 -1 255\n";

    #[test]
    fn ascii_with_colour() {
        let f = parse(ASCII.as_bytes()).unwrap();
        assert_eq!(f.cloud.len(), 2);
        assert_eq!(f.cloud.points[0], [1.0, 2.0, 3.0]);
        assert!(f.cloud.points[1][0].is_nan());
        assert_eq!(f.colours.unwrap(), vec![[255, 0, 0], [0, 0, 255]]);
        assert_eq!(f.viewpoint, None, "identity VIEWPOINT means none");
    }

    #[test]
    fn binary_round_trip_any_field_order_and_f8() {
        // Fields in odd order with an extra field and doubles for z.
        let mut b = b"VERSION 0.7\nFIELDS intensity z y x\nSIZE 2 8 4 4\nTYPE U F F F\nCOUNT 1 1 1 1\nWIDTH 1\nHEIGHT 2\nVIEWPOINT 0.15 0 0.25 0.298836 -0.640856 0.640856 -0.298836\nPOINTS 2\nDATA binary\n".to_vec();
        for (x, y, z) in [(1.0f32, 2.0f32, 3.0f64), (4.0, 5.0, 6.0)] {
            b.extend_from_slice(&7u16.to_le_bytes());
            b.extend_from_slice(&z.to_le_bytes());
            b.extend_from_slice(&y.to_le_bytes());
            b.extend_from_slice(&x.to_le_bytes());
        }
        let f = parse(&b).unwrap();
        assert_eq!(f.cloud.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert!(f.cloud.is_organised());
        assert_eq!(f.viewpoint.unwrap().translation, [0.15, 0.0, 0.25]);
        // Truncation is typed.
        assert!(matches!(parse(&b[..b.len() - 1]), Err(FormatError::Truncated { .. })));
    }

    #[test]
    fn compressed_column_major() {
        let header =
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary_compressed\n";
        let mut raw = Vec::new();
        for v in [1.0f32, 4.0, 2.0, 5.0, 3.0, 6.0] {
            raw.extend_from_slice(&v.to_le_bytes());
        }
        // Literal-only LZF stream: one run of 24 bytes.
        let mut comp = vec![23u8];
        comp.extend_from_slice(&raw);
        let mut b = header.to_vec();
        b.extend_from_slice(&(comp.len() as u32).to_le_bytes());
        b.extend_from_slice(&(raw.len() as u32).to_le_bytes());
        b.extend_from_slice(&comp);
        let f = parse(&b).unwrap();
        assert_eq!(f.cloud.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    }

    #[test]
    fn inconsistent_headers_are_typed_errors() {
        let e = parse(ASCII.replace("POINTS 2", "POINTS 3").as_bytes());
        assert!(matches!(e, Err(FormatError::Inconsistent(_))), "{e:?}");
        let e = parse(ASCII.replace("FIELDS x y z rgb", "FIELDS a y z rgb").as_bytes());
        assert!(matches!(e, Err(FormatError::MissingField("x"))), "{e:?}");
        let e = parse(ASCII.replace("SIZE 4 4 4 4", "SIZE 4 4 4").as_bytes());
        assert!(matches!(e, Err(FormatError::Inconsistent(_))), "{e:?}");
        let e = parse(ASCII.replace("DATA ascii", "DATA zip").as_bytes());
        assert!(matches!(e, Err(FormatError::Unsupported(_))), "{e:?}");
        let e = parse(ASCII.replace("nan 0.5 -1 255\n", "").as_bytes());
        assert!(matches!(e, Err(FormatError::Truncated { .. })), "{e:?}");
        let e = parse(ASCII.replace("DATA ascii\n", "").as_bytes());
        assert!(e.is_err());
    }

    #[test]
    fn writer_round_trips() {
        let c = PointCloud::organised(2, 2, vec![[1.0, 2.0, 3.0], [f32::NAN; 3], [0.0; 3], [-1.0, 0.5, 2.0]]).unwrap();
        let vp = Pose::new([0.1, 0.0, 0.2], [0.5, 0.5, 0.5, 0.5]);
        let f = parse(&write_binary(&c, Some(&vp))).unwrap();
        assert_eq!(f.cloud.width, 2);
        assert_eq!(f.cloud.points[3], [-1.0, 0.5, 2.0]);
        assert!(f.cloud.points[1][0].is_nan());
        assert_eq!(f.viewpoint, Some(vp));
    }
}
