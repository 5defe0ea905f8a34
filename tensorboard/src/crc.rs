//! CRC32C (the Castagnoli polynomial, as in iSCSI and TFRecord) and TFRecord's "masked" CRC.
//!
//! The checksum itself comes from the `crc32c` crate (hardware CRC32 instructions where the
//! CPU has them, a table otherwise); the mask is TFRecord's, from
//! tensorflow/core/lib/hash/crc32c.h: a rotation right by 15 bits plus a constant, so that a
//! CRC of data that itself contains CRCs is not trivially related to them.

/// The constant TFRecord adds to the rotated CRC.
pub const MASK_DELTA: u32 = 0xa282_ead8;

/// CRC32C of `data`.
pub fn crc32c(data: &[u8]) -> u32 {
    crc32c::crc32c(data)
}

/// TFRecord's mask of a CRC: `((crc >> 15) | (crc << 17)) + 0xa282ead8`, wrapping.
pub fn mask(crc: u32) -> u32 {
    crc.rotate_right(15).wrapping_add(MASK_DELTA)
}

/// The masked CRC32C of `data`, as stored in a TFRecord.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    mask(crc32c(data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_known_values() {
        // The check value of CRC-32C, and the test vectors of RFC 3720, B.4.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
        assert_eq!(crc32c(&[0xFFu8; 32]), 0x62A8_AB43);
        let ascending: Vec<u8> = (0u8..32).collect();
        assert_eq!(crc32c(&ascending), 0x46DD_794E);
    }

    #[test]
    fn mask_matches_the_formula_and_tensorboard() {
        let crc = 0xE306_9283u32;
        #[allow(clippy::manual_rotate)] // the formula as TFRecord's documentation gives it
        let by_formula = ((crc >> 15) | (crc << 17)).wrapping_add(0xa282_ead8);
        assert_eq!(mask(crc), by_formula);
        // Worked by hand: crc >> 15 = 0x0001C60D, crc << 17 = 0x25060000 (mod 2^32),
        // OR = 0x2507C60D, + 0xA282EAD8 = 0xC78AB0E5. TensorBoard's own
        // pywrap_tensorflow.masked_crc32c(b"123456789") gives the same.
        assert_eq!(masked_crc32c(b"123456789"), 0xC78A_B0E5);
        // The sum wraps: a CRC whose rotation is at least 2^32 - MASK_DELTA.
        assert_eq!(mask(0xFFFF_FFFF), 0xa282_ead7);
    }
}
