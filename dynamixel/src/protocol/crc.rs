//! CRC-16 of Protocol 2.0: polynomial 0x8005, init 0, no reflection, no final XOR
//! (CRC-16/BUYPASS). It covers the header through the last (stuffed) parameter.

const POLY: u16 = 0x8005;

/// The byte-at-a-time table, built at compile time from the polynomial.
const TABLE: [u16; 256] = build_table();

const fn build_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ POLY
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

/// Continues a CRC over more bytes (the Fast replies need running CRCs).
pub fn update(mut crc: u16, bytes: &[u8]) -> u16 {
    for &b in bytes {
        crc = (crc << 8) ^ TABLE[usize::from(((crc >> 8) as u8) ^ b)];
    }
    crc
}

/// The CRC of a whole byte slice.
pub fn crc16(bytes: &[u8]) -> u16 {
    update(0, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_starts_as_documented() {
        assert_eq!(&TABLE[..4], &[0x0000, 0x8005, 0x800F, 0x000A]);
        assert_eq!(TABLE[255], 0x0202);
    }

    #[test]
    fn check_value_of_buypass() {
        assert_eq!(crc16(b"123456789"), 0xFEE8);
    }

    #[test]
    fn running_update_equals_one_shot() {
        let data = b"\xFF\xFF\xFD\x00\x01\x03\x00\x01";
        assert_eq!(update(update(0, &data[..3]), &data[3..]), crc16(data));
        assert_eq!(crc16(data), 0x4E19);
    }
}
