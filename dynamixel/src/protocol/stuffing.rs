//! Byte stuffing: inside INST..last parameter every `FF FF FD` is followed by an extra `FD`,
//! so that a header can never appear inside a packet body.

/// Appends `body` to `out`, stuffed.
pub fn stuff_into(body: &[u8], out: &mut Vec<u8>) {
    for (i, &b) in body.iter().enumerate() {
        out.push(b);
        if b == 0xFD && i >= 2 && body[i - 1] == 0xFF && body[i - 2] == 0xFF {
            out.push(0xFD);
        }
    }
}

/// Removes the stuffing from a received body. A `FF FF FD` not followed by `FD` is kept as
/// it is (lenient, as the ROBOTIS SDK is).
pub fn unstuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len());
    let mut i = 0;
    while i < body.len() {
        let b = body[i];
        out.push(b);
        i += 1;
        let n = out.len();
        let pattern_just_completed =
            b == 0xFD && n >= 3 && out[n - 2] == 0xFF && out[n - 3] == 0xFF;
        // Skip the stuffed FD. It is never pushed, so the next byte is checked against
        // `FF FD` and cannot complete the pattern again by mistake.
        if pattern_just_completed && body.get(i) == Some(&0xFD) {
            i += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stuffed(body: &[u8]) -> Vec<u8> {
        let mut v = Vec::new();
        stuff_into(body, &mut v);
        v
    }

    #[test]
    fn examples() {
        assert_eq!(
            stuffed(&[0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00]),
            [0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0x00]
        );
        assert_eq!(
            stuffed(&[0xFF, 0xFF, 0xFD, 0xFD]),
            [0xFF, 0xFF, 0xFD, 0xFD, 0xFD]
        );
        assert_eq!(
            stuffed(&[0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD]),
            [0xFF, 0xFF, 0xFD, 0xFD, 0xFF, 0xFF, 0xFD, 0xFD]
        );
        assert_eq!(stuffed(&[0xFF, 0xFD, 0xFD]), [0xFF, 0xFD, 0xFD]);
    }

    #[test]
    fn round_trip_of_awkward_bodies() {
        let cases: [&[u8]; 6] = [
            &[],
            &[0xFD, 0xFD, 0xFD],
            &[0xFF, 0xFF, 0xFD, 0xFD, 0xFD],
            &[0xFF, 0xFF, 0xFF, 0xFD, 0xFD, 0xFF, 0xFF, 0xFD],
            &[0xFF; 9],
            &[0x01, 0xFF, 0xFF, 0xFD],
        ];
        for body in cases {
            assert_eq!(unstuff(&stuffed(body)), body, "body {body:02X?}");
        }
    }

    #[test]
    fn round_trip_of_every_short_body_over_the_special_bytes() {
        let alphabet = [0x00, 0xFD, 0xFF];
        for len in 0..=7u32 {
            for code in 0..3usize.pow(len) {
                let mut c = code;
                let body: Vec<u8> = (0..len)
                    .map(|_| {
                        let b = alphabet[c % 3];
                        c /= 3;
                        b
                    })
                    .collect();
                let s = stuffed(&body);
                assert!(
                    !s.windows(4).any(|w| w == [0xFF, 0xFF, 0xFD, 0x00]),
                    "header inside {s:02X?}"
                );
                assert_eq!(unstuff(&s), body);
            }
        }
    }
}
