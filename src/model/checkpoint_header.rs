//! Checks a safetensors file's framing before anything in it is trusted: the
//! 8-byte header length against the file's size (so a hostile length such as
//! 2^60 is refused before any read or allocation), then the JSON header entry
//! by entry, so that every refusal names the tensor and says what is wrong
//! (the `safetensors` crate's own errors name neither).
//!
//! Layout (safetensors' format): u64 little-endian header length N, N bytes
//! of JSON `{"NAME": {"dtype", "shape", "data_offsets": [s, e]}, ...,
//! "__metadata__": {str: str}}`, then the tensor bytes, which the offsets
//! (relative to the end of the header) must cover exactly, without gaps.

use serde_json::Value;

/// The `safetensors` crate's limit on the header (100 MB).
pub const MAX_HEADER_BYTES: u64 = 100_000_000;

/// Bytes per element of a safetensors dtype name; `None` for an unknown one.
pub fn dtype_size(dtype: &str) -> Option<usize> {
    Some(match dtype {
        "BOOL" | "U8" | "I8" | "F8_E5M2" | "F8_E4M3" => 1,
        "I16" | "U16" | "F16" | "BF16" => 2,
        "I32" | "U32" | "F32" => 4,
        "I64" | "U64" | "F64" => 8,
        _ => return None,
    })
}

/// The header length stored in the first 8 bytes of a file of `file_len`
/// bytes, if it fits in the file and under [`MAX_HEADER_BYTES`].
pub fn header_len(prefix: &[u8], file_len: u64) -> Result<usize, String> {
    if prefix.len() < 8 || file_len < 8 {
        return Err(format!(
            "{file_len} bytes: too short for a safetensors file (it starts with an 8-byte header length)"
        ));
    }
    let n = u64::from_le_bytes(prefix[..8].try_into().expect("8 bytes"));
    if n > file_len - 8 {
        return Err(format!(
            "header length {n} bytes is more than the {} bytes that follow it (truncated, or not a safetensors file)",
            file_len - 8
        ));
    }
    if n > MAX_HEADER_BYTES {
        return Err(format!(
            "header length {n} bytes is over the {MAX_HEADER_BYTES}-byte limit of safetensors"
        ));
    }
    Ok(n as usize)
}

/// Checks the JSON `header`, given `data_len` bytes of tensor data after it.
pub fn check_header(header: &[u8], data_len: usize) -> Result<(), String> {
    let text = std::str::from_utf8(header).map_err(|e| format!("header is not UTF-8 ({e})"))?;
    let v: Value = serde_json::from_str(text).map_err(|e| format!("header is not JSON ({e})"))?;
    let Value::Object(map) = v else {
        return Err("header is JSON but not an object of tensors".into());
    };
    let mut spans: Vec<(usize, usize, &str)> = Vec::new();
    for (name, entry) in &map {
        if name == "__metadata__" {
            let ok = entry
                .as_object()
                .is_some_and(|m| m.values().all(Value::is_string));
            if !ok {
                return Err("header __metadata__ is not an object of strings".into());
            }
            continue;
        }
        spans.push(check_entry(name, entry, data_len)?);
    }
    spans.sort();
    let mut at = 0usize;
    for &(s, e, name) in &spans {
        if s != at {
            return Err(format!(
                "tensor {name}: data_offsets [{s}, {e}] {} the previous tensor's end {at}",
                if s < at {
                    "overlap"
                } else {
                    "leave a gap after"
                }
            ));
        }
        at = e;
    }
    if at != data_len {
        return Err(format!(
            "the tensors' data_offsets end at byte {at} but {data_len} bytes follow the header ({})",
            if at > data_len {
                "truncated file"
            } else {
                "trailing bytes"
            }
        ));
    }
    Ok(())
}

/// One tensor entry: known dtype, integer shape, offsets that hold exactly
/// shape × dtype bytes and lie within the data. Returns (start, end, name).
fn check_entry<'a>(
    name: &'a str,
    entry: &Value,
    data_len: usize,
) -> Result<(usize, usize, &'a str), String> {
    let field = |k: &str| {
        entry
            .get(k)
            .ok_or_else(|| format!("tensor {name}: header entry has no {k}"))
    };
    let dtype = field("dtype")?
        .as_str()
        .ok_or_else(|| format!("tensor {name}: dtype is not a string"))?;
    let size =
        dtype_size(dtype).ok_or_else(|| format!("tensor {name}: unknown dtype {dtype:?}"))?;
    let shape = field("shape")?
        .as_array()
        .ok_or_else(|| format!("tensor {name}: shape is not a list"))?;
    let dims = shape
        .iter()
        .map(|d| d.as_u64().and_then(|d| usize::try_from(d).ok()))
        .collect::<Option<Vec<usize>>>()
        .ok_or_else(|| {
            format!(
                "tensor {name}: shape {} is not a list of sizes",
                field("shape").expect("read above")
            )
        })?;
    let nbytes = dims
        .iter()
        .try_fold(size, |n, &d| n.checked_mul(d))
        .ok_or_else(|| format!("tensor {name}: shape {dims:?} overflows"))?;
    let offsets = field("data_offsets")?;
    let (s, e) = match offsets.as_array().map(|a| a.as_slice()) {
        Some([s, e]) => match (s.as_u64(), e.as_u64()) {
            (Some(s), Some(e)) => (s, e),
            _ => {
                return Err(format!(
                    "tensor {name}: data_offsets {offsets} are not byte offsets"
                ))
            }
        },
        _ => {
            return Err(format!(
                "tensor {name}: data_offsets {offsets} is not [start, end]"
            ))
        }
    };
    if s > e || e > data_len as u64 {
        return Err(format!(
            "tensor {name}: data_offsets [{s}, {e}] do not lie within the {data_len} bytes of tensor data{}",
            if s <= e { " (truncated file?)" } else { "" }
        ));
    }
    let (s, e) = (s as usize, e as usize);
    if e - s != nbytes {
        return Err(format!(
            "tensor {name}: {dtype} with shape {dims:?} is {nbytes} bytes but its data_offsets span {}",
            e - s
        ));
    }
    Ok((s, e, name))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_length_against_the_file() {
        let two60 = (1u64 << 60).to_le_bytes();
        let e = header_len(&two60, 1000).unwrap_err();
        assert!(
            e.contains("1152921504606846976") && e.contains("992 bytes"),
            "{e}"
        );
        assert!(header_len(&[1, 0, 0], 3).unwrap_err().contains("too short"));
        assert_eq!(header_len(&2u64.to_le_bytes(), 10).unwrap(), 2);
    }

    #[test]
    fn entries_are_named_in_errors() {
        let ok =
            br#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"__metadata__":{"k":"v"}}"#;
        check_header(ok, 8).unwrap();
        let e = check_header(ok, 4).unwrap_err();
        assert!(e.contains("tensor a") && e.contains("truncated"), "{e}");
        let e = check_header(ok, 12).unwrap_err();
        assert!(e.contains("trailing"), "{e}");
        let bad = br#"{"w":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#;
        let e = check_header(bad, 8).unwrap_err();
        assert!(e.contains("tensor w") && e.contains("12 bytes"), "{e}");
        let e = check_header(b"{not json", 0).unwrap_err();
        assert!(e.contains("not JSON"), "{e}");
        let gap = br#"{"a":{"dtype":"U8","shape":[1],"data_offsets":[0,1]},"b":{"dtype":"U8","shape":[1],"data_offsets":[2,3]}}"#;
        let e = check_header(gap, 3).unwrap_err();
        assert!(e.contains("tensor b") && e.contains("gap"), "{e}");
        let huge = br#"{"a":{"dtype":"F64","shape":[4294967296,4294967296],"data_offsets":[0,0]}}"#;
        assert!(check_header(huge, 0).unwrap_err().contains("overflows"));
    }
}
