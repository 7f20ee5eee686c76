//! The MAVLink signing key named by `mavlink.signing_key_file`: read and checked by one
//! function, so `aadc config` refuses the same files `aadc run` would.

use std::path::Path;

use super::ConfigError;

/// The key in the file at `path`: 64 hexadecimal characters (the 32-byte key, as
/// `sha256(passphrase).hexdigest()` gives it for pymavlink's `setup_signing`), surrounding
/// white space ignored.
pub(super) fn read(path: &Path) -> Result<[u8; 32], ConfigError> {
    let invalid = |reason: String| ConfigError::SigningKey {
        path: path.to_path_buf(),
        reason,
    };
    let text =
        std::fs::read_to_string(path).map_err(|e| invalid(format!("cannot read it: {e}")))?;
    parse_hex(text.trim()).map_err(invalid)
}

fn parse_hex(text: &str) -> Result<[u8; 32], String> {
    let expected = "expected 64 hexadecimal characters (e.g. `sha256sum` of a passphrase)";
    if text.chars().count() != 64 {
        return Err(format!(
            "{expected}, got {} characters",
            text.chars().count()
        ));
    }
    if let Some((at, c)) = text.char_indices().find(|(_, c)| !c.is_ascii_hexdigit()) {
        return Err(format!("{expected}, got {c:?} at character {}", at + 1));
    }
    let mut key = [0u8; 32];
    for (i, byte) in key.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
    }
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_keys_parse_and_anything_else_is_refused() {
        let hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF";
        let key = parse_hex(hex).unwrap();
        assert_eq!(key[1], 0x11);
        assert_eq!(key[31], 0xff);
        assert!(parse_hex("abc").unwrap_err().contains("got 3 characters"));
        let bad = parse_hex(&format!("{}zz", "00".repeat(31))).unwrap_err();
        assert!(bad.contains("'z' at character 63"), "{bad}");
        // 64 characters, but not all one byte each.
        assert!(parse_hex(&format!("{}é", "0".repeat(63))).is_err());
    }
}
