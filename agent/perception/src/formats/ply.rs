//! PLY: `ascii`, `binary_little_endian`, `binary_big_endian`. The vertex element's x y z
//! (float or double) are read, red/green/blue (uchar) kept as colour, other properties
//! skipped; elements before the vertices are skipped, list properties included.

use super::{split_header, CloudFile, FormatError};
use legi_core::PointCloud;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn read(self, b: &[u8], big: bool) -> f64 {
        macro_rules! rd {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                (if big { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }) as f64
            }};
        }
        match self {
            Scalar::I8 => f64::from(b[0] as i8),
            Scalar::U8 => f64::from(b[0]),
            Scalar::I16 => rd!(i16, 2),
            Scalar::U16 => rd!(u16, 2),
            Scalar::I32 => rd!(i32, 4),
            Scalar::U32 => rd!(u32, 4),
            Scalar::F32 => rd!(f32, 4),
            Scalar::F64 => rd!(f64, 8),
        }
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar { name: String, ty: Scalar },
    List { count: Scalar, item: Scalar },
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Ascii,
    Little,
    Big,
}

fn bad(line: usize, why: impl Into<String>) -> FormatError {
    FormatError::BadHeader { line, why: why.into() }
}

fn parse_header(lines: &[(usize, &str)]) -> Result<(Format, Vec<Element>), FormatError> {
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for &(n, line) in lines {
        let toks: Vec<&str> = line.split_whitespace().collect();
        match toks.as_slice() {
            ["ply"] | ["end_header"] | [] => {}
            ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, _version] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::Little,
                    "binary_big_endian" => Format::Big,
                    other => return Err(FormatError::Unsupported(format!("PLY format {other}"))),
                })
            }
            ["element", name, count] => {
                let count = count.parse::<usize>().map_err(|_| bad(n, format!("element count {count:?}")))?;
                elements.push(Element { name: name.to_string(), count, props: Vec::new() });
            }
            ["property", "list", c, i, _name] => {
                let e = elements.last_mut().ok_or_else(|| bad(n, "property before any element"))?;
                let count = Scalar::parse(c).ok_or_else(|| bad(n, format!("type {c:?}")))?;
                let item = Scalar::parse(i).ok_or_else(|| bad(n, format!("type {i:?}")))?;
                if matches!(count, Scalar::F32 | Scalar::F64) {
                    return Err(bad(n, "list count must be an integer type"));
                }
                e.props.push(Property::List { count, item });
            }
            ["property", t, name] => {
                let e = elements.last_mut().ok_or_else(|| bad(n, "property before any element"))?;
                let ty = Scalar::parse(t).ok_or_else(|| bad(n, format!("type {t:?}")))?;
                e.props.push(Property::Scalar { name: name.to_string(), ty });
            }
            _ => return Err(bad(n, format!("cannot read {line:?}"))),
        }
    }
    let format = format.ok_or(FormatError::MissingHeader("format"))?;
    Ok((format, elements))
}

/// Where element values come from. The ascii and binary bodies are walked the same way
/// (elements in order, items, properties, lists skipped) and differ only here.
trait ValueSource {
    /// The next scalar of type `ty`, for item `item` of the current element.
    fn scalar(&mut self, ty: Scalar, item: usize) -> Result<f64, FormatError>;

    /// The length of a list whose count has type `count`.
    fn list_len(&mut self, count: Scalar, item: usize) -> Result<usize, FormatError>;

    /// Skips `len` list entries of type `ty`.
    fn skip(&mut self, ty: Scalar, len: usize, item: usize) -> Result<(), FormatError>;
}

/// Whitespace-separated numbers; the types in the header do not change how they are read.
struct Ascii<'a> {
    tokens: std::str::SplitWhitespace<'a>,
    /// The vertex count, reported when the tokens run out.
    vertices: usize,
}

impl Ascii<'_> {
    fn next(&mut self, item: usize) -> Result<f64, FormatError> {
        let t = self.tokens.next().ok_or(FormatError::Truncated { needed: self.vertices as u64, have: item as u64 })?;
        t.parse::<f64>().map_err(|_| FormatError::BadData { point: item, why: format!("{t:?} is not a number") })
    }
}

impl ValueSource for Ascii<'_> {
    fn scalar(&mut self, _ty: Scalar, item: usize) -> Result<f64, FormatError> {
        self.next(item)
    }

    fn list_len(&mut self, _count: Scalar, item: usize) -> Result<usize, FormatError> {
        // Skipping costs a token per entry, so a bound keeps a lying count from looping long.
        let c = self.next(item)?;
        if !(0.0..=1e6).contains(&c) {
            return Err(FormatError::BadData { point: item, why: format!("list length {c}") });
        }
        Ok(c as usize)
    }

    fn skip(&mut self, _ty: Scalar, len: usize, item: usize) -> Result<(), FormatError> {
        for _ in 0..len {
            self.next(item)?;
        }
        Ok(())
    }
}

/// A cursor over binary element data.
struct Bin<'a> {
    data: &'a [u8],
    pos: usize,
    big: bool,
}

impl Bin<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], FormatError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        let end = end.ok_or(FormatError::Truncated {
            needed: (self.pos as u64).saturating_add(n as u64),
            have: self.data.len() as u64,
        })?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }
}

impl ValueSource for Bin<'_> {
    fn scalar(&mut self, ty: Scalar, _item: usize) -> Result<f64, FormatError> {
        let big = self.big;
        Ok(ty.read(self.take(ty.size())?, big))
    }

    fn list_len(&mut self, count: Scalar, item: usize) -> Result<usize, FormatError> {
        // Skipping is one bounds-checked step, so any count is cheap; a negative one is empty.
        let c = self.scalar(count, item)?;
        Ok(if c >= 0.0 { c as usize } else { 0 })
    }

    fn skip(&mut self, ty: Scalar, len: usize, _item: usize) -> Result<(), FormatError> {
        self.take(len.saturating_mul(ty.size())).map(|_| ())
    }
}

/// Walks the elements up to and including the vertices (`elements[vi]`), skipping the others,
/// and collects the vertices' points and colours.
fn read_vertices(
    src: &mut impl ValueSource,
    elements: &[Element],
    vi: usize,
    lay: &VertexLayout,
    pts: &mut Vec<[f32; 3]>,
    mut colours: Option<&mut Vec<[u8; 3]>>,
) -> Result<(), FormatError> {
    let mut values = Vec::new();
    for e in &elements[..=vi] {
        let is_vertex = e.name == "vertex";
        if e.props.is_empty() {
            continue; // zero bytes per item: nothing to skip, however many there are
        }
        for k in 0..e.count {
            values.clear();
            for p in &e.props {
                match *p {
                    Property::Scalar { ty, .. } => values.push(src.scalar(ty, k)?),
                    Property::List { count, item } => {
                        let len = src.list_len(count, k)?;
                        src.skip(item, len, k)?;
                        values.push(f64::NAN);
                    }
                }
            }
            if is_vertex {
                push_vertex(&values, lay, pts, colours.as_deref_mut());
            }
        }
    }
    Ok(())
}

/// Positions of x, y, z, red, green, blue among the vertex's scalar properties.
struct VertexLayout {
    xyz: [usize; 3],
    rgb: Option<[usize; 3]>,
}

fn vertex_layout(v: &Element) -> Result<VertexLayout, FormatError> {
    let find = |name: &str| v.props.iter().position(|p| matches!(p, Property::Scalar { name: n, .. } if n == name));
    let mut xyz = [0usize; 3];
    for (k, name) in [(0, "x"), (1, "y"), (2, "z")] {
        let i = find(name).ok_or(FormatError::MissingField(["x", "y", "z"][k]))?;
        if let Property::Scalar { ty, .. } = v.props[i] {
            if !matches!(ty, Scalar::F32 | Scalar::F64) {
                return Err(FormatError::Unsupported(format!("vertex {name} must be float or double")));
            }
        }
        xyz[k] = i;
    }
    let rgb = match (find("red"), find("green"), find("blue")) {
        (Some(r), Some(g), Some(b)) => Some([r, g, b]),
        _ => None,
    };
    Ok(VertexLayout { xyz, rgb })
}

fn colour(v: f64) -> u8 {
    v.clamp(0.0, 255.0) as u8
}

/// Parses a PLY file's vertices as an unorganised cloud.
pub fn parse(bytes: &[u8]) -> Result<CloudFile, FormatError> {
    let (lines, data_start) = split_header(bytes, "end_header", 10_000)?;
    if lines.first().map(|l| l.1.trim()) != Some("ply") {
        return Err(FormatError::UnknownFormat);
    }
    let (format, elements) = parse_header(&lines)?;
    let vi = elements.iter().position(|e| e.name == "vertex").ok_or(FormatError::MissingField("vertex"))?;
    let lay = vertex_layout(&elements[vi])?;
    let data = &bytes[data_start..];
    let n = elements[vi].count;
    // Every vertex needs at least one byte, so a larger count is a truncated file; checking
    // first keeps a lying header from making us allocate.
    if n > data.len() {
        return Err(FormatError::Truncated { needed: n as u64, have: data.len() as u64 });
    }
    let mut pts = Vec::with_capacity(n);
    let mut colours: Option<Vec<[u8; 3]>> = lay.rgb.map(|_| Vec::with_capacity(n));
    match format {
        Format::Ascii => {
            let text = std::str::from_utf8(data)
                .map_err(|_| FormatError::BadData { point: 0, why: "ascii data is not text".into() })?;
            let mut src = Ascii { tokens: text.split_whitespace(), vertices: n };
            read_vertices(&mut src, &elements, vi, &lay, &mut pts, colours.as_mut())?;
        }
        Format::Little | Format::Big => {
            let mut src = Bin { data, pos: 0, big: format == Format::Big };
            read_vertices(&mut src, &elements, vi, &lay, &mut pts, colours.as_mut())?;
        }
    }
    Ok(CloudFile { cloud: PointCloud::unorganised(pts), colours, viewpoint: None })
}

fn push_vertex(values: &[f64], lay: &VertexLayout, pts: &mut Vec<[f32; 3]>, colours: Option<&mut Vec<[u8; 3]>>) {
    pts.push(lay.xyz.map(|i| values[i] as f32));
    if let (Some(c), Some(rgb)) = (colours, lay.rgb) {
        c.push(rgb.map(|i| colour(values[i])));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_with_faces_after_vertices() {
        let s = "ply\nformat ascii 1.0\ncomment test\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n1 2 3 255 0 0\n4 5 6 0 255 0\n3 0 1 1\n";
        let f = parse(s.as_bytes()).unwrap();
        assert_eq!(f.cloud.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(f.colours.unwrap()[1], [0, 255, 0]);
    }

    fn binary(big: bool) -> Vec<u8> {
        let fmt = if big { "binary_big_endian" } else { "binary_little_endian" };
        let mut b = format!("ply\nformat {fmt} 1.0\nelement camera 1\nproperty list uchar float view\nelement vertex 2\nproperty double x\nproperty float y\nproperty float z\nproperty int flags\nend_header\n").into_bytes();
        // camera: a list of 2 floats to skip.
        b.push(2);
        for v in [9.0f32, 9.0] {
            b.extend_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() });
        }
        for (x, y, z) in [(1.0f64, 2.0f32, 3.0f32), (4.0, 5.0, 6.0)] {
            b.extend_from_slice(&if big { x.to_be_bytes() } else { x.to_le_bytes() });
            b.extend_from_slice(&if big { y.to_be_bytes() } else { y.to_le_bytes() });
            b.extend_from_slice(&if big { z.to_be_bytes() } else { z.to_le_bytes() });
            b.extend_from_slice(&7i32.to_le_bytes());
        }
        b
    }

    #[test]
    fn binary_both_endians() {
        for big in [false, true] {
            let b = binary(big);
            let f = parse(&b).unwrap();
            assert_eq!(f.cloud.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], "big={big}");
            assert!(matches!(parse(&b[..b.len() - 3]), Err(FormatError::Truncated { .. })));
        }
    }

    #[test]
    fn bad_headers_are_typed() {
        assert!(matches!(
            parse(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n"),
            Err(FormatError::MissingField("y"))
        ));
        assert!(matches!(parse(b"ply\nformat zip 1.0\nend_header\n"), Err(FormatError::Unsupported(_))));
        assert!(matches!(parse(b"ply\nformat ascii 1.0\nelement vertex 1\n"), Err(FormatError::MissingHeader(_))));
        assert!(parse(b"ply\nformat ascii 1.0\nelement vertex 9999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n").is_err());
    }

    #[test]
    fn ascii_skips_elements_and_lists_before_the_vertices() {
        // Both readers walk elements the same way; this is the ascii side of the binary test's
        // camera element: a list and a scalar to skip before the vertices.
        let head = "ply\nformat ascii 1.0\nelement camera 2\nproperty list uchar float view\nproperty int id\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
        let f = parse(format!("{head}2 9 9 1\n0 2\n1 2 3\n4 5 6\n").as_bytes()).unwrap();
        assert_eq!(f.cloud.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert!(f.colours.is_none());
        assert!(matches!(
            parse(format!("{head}2 9 9 1\n0 2\n1 2 3\n4 5").as_bytes()),
            Err(FormatError::Truncated { .. })
        ));
        assert!(matches!(
            parse(format!("{head}2 9 9 1\n0 2\n1 x 3\n4 5 6\n").as_bytes()),
            Err(FormatError::BadData { point: 0, .. })
        ));
        assert!(matches!(
            parse(format!("{head}-1 1\n0 2\n1 2 3\n4 5 6\n").as_bytes()),
            Err(FormatError::BadData { .. })
        ));
    }

    #[test]
    fn binary_negative_list_count_is_an_empty_list() {
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement camera 1\nproperty list char float view\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
        b.push(-1i8 as u8);
        for v in [1.0f32, 2.0, 3.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(parse(&b).unwrap().cloud.points, vec![[1.0, 2.0, 3.0]]);
    }
}
