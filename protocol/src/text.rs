//! Fixed-size, NUL-padded UTF-8 text fields (names, reasons, metadata).

use crate::error::ProtocolError;

/// Encodes `s` into a NUL-padded array; an error when it does not fit (never truncates a name
/// silently).
pub fn encode<const N: usize>(s: &str) -> Result<[u8; N], ProtocolError> {
    let bytes = s.as_bytes();
    if bytes.len() > N {
        return Err(ProtocolError::TextTooLong {
            len: bytes.len(),
            capacity: N,
        });
    }
    let mut out = [0u8; N];
    out[..bytes.len()].copy_from_slice(bytes);
    Ok(out)
}

/// Encodes `s`, cutting it at the last character boundary that fits: for human-readable
/// reasons, where a shortened message beats no message. Allocation-free.
pub fn encode_lossy<const N: usize>(s: &str) -> [u8; N] {
    let mut end = s.len().min(N);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    let mut out = [0u8; N];
    out[..end].copy_from_slice(&s.as_bytes()[..end]);
    out
}

/// Decodes up to the first NUL; an error when the bytes are not UTF-8.
pub fn decode(bytes: &[u8]) -> Result<&str, ProtocolError> {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    core::str::from_utf8(&bytes[..end]).map_err(|_| ProtocolError::TextNotUtf8)
}

/// Decodes up to the first NUL, replacing a field that is not UTF-8 by a fixed marker (for
/// display of reasons).
pub fn decode_lossy(bytes: &[u8]) -> &str {
    decode(bytes).unwrap_or("<not UTF-8>")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_limits() {
        let a: [u8; 8] = encode("abc").unwrap();
        assert_eq!(decode(&a).unwrap(), "abc");
        let full: [u8; 3] = encode("xyz").unwrap();
        assert_eq!(decode(&full).unwrap(), "xyz");
        assert_eq!(
            encode::<2>("xyz"),
            Err(ProtocolError::TextTooLong {
                len: 3,
                capacity: 2
            })
        );
        // "é" is two bytes: a cut in the middle backs off to the boundary.
        let cut: [u8; 2] = encode_lossy("aé");
        assert_eq!(decode(&cut).unwrap(), "a");
        assert_eq!(decode(&[0xff, 0xfe]), Err(ProtocolError::TextNotUtf8));
    }
}
