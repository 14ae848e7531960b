//! A small DEFLATE (RFC 1951) decoder that stops after a given number of output bytes.
//!
//! The npz reader uses it to look at the first bytes of a compressed entry (the npy header)
//! before handing the entry to the full-speed decoder: sizes and the header's syntax are checked
//! first, so a hostile header cannot make the full decoder allocate or backtrack. It decodes
//! canonical Huffman codes one bit at a time (as zlib's `puff.c` does): slow, but only a few KiB
//! are ever asked of it. Every malformed stream is an error, never a panic.

#[derive(Debug, PartialEq, Eq)]
pub enum InflateError {
    /// The compressed bytes end before the output asked for (or the final block) is complete.
    Truncated,
    /// The stream is not valid DEFLATE.
    Invalid(&'static str),
}

struct State<'a> {
    input: &'a [u8],
    pos: usize,
    bit_buf: u32,
    bit_cnt: u32,
    out: Vec<u8>,
    max_out: usize,
}

const MAX_BITS: usize = 15;

struct Huffman {
    count: [u16; MAX_BITS + 1],
    symbol: Vec<u16>,
}

impl Huffman {
    /// Builds the decoding tables from code lengths; incomplete codes are allowed only where
    /// RFC 1951 allows them (a single distance code), over-subscribed ones are an error.
    fn new(lengths: &[u8]) -> Result<Huffman, InflateError> {
        let mut count = [0u16; MAX_BITS + 1];
        for &l in lengths {
            count[l as usize] += 1;
        }
        let mut left: i32 = 1;
        for &c in &count[1..] {
            left <<= 1;
            left -= c as i32;
            if left < 0 {
                return Err(InflateError::Invalid("over-subscribed Huffman code"));
            }
        }
        let mut offs = [0u16; MAX_BITS + 1];
        for len in 1..MAX_BITS {
            offs[len + 1] = offs[len] + count[len];
        }
        let mut symbol = vec![0u16; lengths.len()];
        for (sym, &l) in lengths.iter().enumerate() {
            if l != 0 {
                symbol[offs[l as usize] as usize] = sym as u16;
                offs[l as usize] += 1;
            }
        }
        Ok(Huffman { count, symbol })
    }
}

impl State<'_> {
    fn bits(&mut self, need: u32) -> Result<u32, InflateError> {
        let mut val = self.bit_buf as u64;
        while self.bit_cnt < need {
            let b = *self.input.get(self.pos).ok_or(InflateError::Truncated)?;
            self.pos += 1;
            val |= (b as u64) << self.bit_cnt;
            self.bit_cnt += 8;
        }
        self.bit_buf = (val >> need) as u32;
        self.bit_cnt -= need;
        Ok((val & ((1u64 << need) - 1)) as u32)
    }

    fn decode(&mut self, h: &Huffman) -> Result<u16, InflateError> {
        let (mut code, mut first, mut index) = (0i32, 0i32, 0i32);
        for len in 1..=MAX_BITS {
            code |= self.bits(1)? as i32;
            let count = h.count[len] as i32;
            if code - count < first {
                return h
                    .symbol
                    .get((index + (code - first)) as usize)
                    .copied()
                    .ok_or(InflateError::Invalid("bad Huffman code"));
            }
            index += count;
            first += count;
            first <<= 1;
            code <<= 1;
        }
        Err(InflateError::Invalid("ran out of Huffman codes"))
    }

    fn full(&self) -> bool {
        self.out.len() >= self.max_out
    }

    fn stored(&mut self) -> Result<(), InflateError> {
        self.bit_buf = 0;
        self.bit_cnt = 0;
        let hdr = self.input.get(self.pos..self.pos + 4).ok_or(InflateError::Truncated)?;
        let len = u16::from_le_bytes([hdr[0], hdr[1]]);
        let nlen = u16::from_le_bytes([hdr[2], hdr[3]]);
        if len != !nlen {
            return Err(InflateError::Invalid("stored block length check"));
        }
        self.pos += 4;
        let take = (len as usize).min(self.max_out - self.out.len());
        let data = self.input.get(self.pos..self.pos + take).ok_or(InflateError::Truncated)?;
        self.out.extend_from_slice(data);
        self.pos += len as usize;
        Ok(())
    }

    fn codes(&mut self, lencode: &Huffman, distcode: &Huffman) -> Result<(), InflateError> {
        const LBASE: [u16; 29] = [
            3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258,
        ];
        const LEXT: [u8; 29] = [
            0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0,
        ];
        const DBASE: [u16; 30] = [
            1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513, 769, 1025, 1537, 2049, 3073, 4097, 6145, 8193, 12289,
            16385, 24577,
        ];
        const DEXT: [u8; 30] = [
            0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13,
        ];
        loop {
            if self.full() {
                return Ok(());
            }
            let sym = self.decode(lencode)? as usize;
            if sym < 256 {
                self.out.push(sym as u8);
            } else if sym == 256 {
                return Ok(());
            } else {
                let s = sym - 257;
                if s >= 29 {
                    return Err(InflateError::Invalid("bad length symbol"));
                }
                let len = LBASE[s] as usize + self.bits(LEXT[s] as u32)? as usize;
                let d = self.decode(distcode)? as usize;
                if d >= 30 {
                    return Err(InflateError::Invalid("bad distance symbol"));
                }
                let dist = DBASE[d] as usize + self.bits(DEXT[d] as u32)? as usize;
                if dist > self.out.len() {
                    return Err(InflateError::Invalid("distance too far back"));
                }
                for _ in 0..len {
                    if self.full() {
                        break;
                    }
                    let b = self.out[self.out.len() - dist];
                    self.out.push(b);
                }
            }
        }
    }

    fn fixed(&mut self) -> Result<(), InflateError> {
        let mut lengths = [0u8; 288];
        for (i, l) in lengths.iter_mut().enumerate() {
            *l = match i {
                0..=143 => 8,
                144..=255 => 9,
                256..=279 => 7,
                _ => 8,
            };
        }
        let lencode = Huffman::new(&lengths)?;
        let distcode = Huffman::new(&[5u8; 30])?;
        self.codes(&lencode, &distcode)
    }

    fn dynamic(&mut self) -> Result<(), InflateError> {
        const ORDER: [usize; 19] = [16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15];
        let nlen = self.bits(5)? as usize + 257;
        let ndist = self.bits(5)? as usize + 1;
        let ncode = self.bits(4)? as usize + 4;
        if nlen > 286 || ndist > 30 {
            return Err(InflateError::Invalid("bad dynamic block counts"));
        }
        let mut lengths = [0u8; 320];
        for &o in ORDER.iter().take(ncode) {
            lengths[o] = self.bits(3)? as u8;
        }
        let lencode = Huffman::new(&lengths[..19])?;
        let mut index = 0;
        while index < nlen + ndist {
            let sym = self.decode(&lencode)?;
            if sym < 16 {
                lengths[index] = sym as u8;
                index += 1;
            } else {
                let (value, repeat) = match sym {
                    16 => {
                        if index == 0 {
                            return Err(InflateError::Invalid("repeat with no previous length"));
                        }
                        (lengths[index - 1], 3 + self.bits(2)? as usize)
                    }
                    17 => (0, 3 + self.bits(3)? as usize),
                    _ => (0, 11 + self.bits(7)? as usize),
                };
                if index + repeat > nlen + ndist {
                    return Err(InflateError::Invalid("too many code lengths"));
                }
                for _ in 0..repeat {
                    lengths[index] = value;
                    index += 1;
                }
            }
        }
        if lengths[256] == 0 {
            return Err(InflateError::Invalid("no end-of-block code"));
        }
        let lencode = Huffman::new(&lengths[..nlen])?;
        let distcode = Huffman::new(&lengths[nlen..nlen + ndist])?;
        self.codes(&lencode, &distcode)
    }
}

/// Decompresses raw DEFLATE `input` until the final block ends or `max_out` bytes are out
/// (whichever comes first). A stream that ends early is [`InflateError::Truncated`] unless
/// `max_out` bytes were produced before its end.
pub fn inflate_prefix(input: &[u8], max_out: usize) -> Result<Vec<u8>, InflateError> {
    let mut s = State {
        input,
        pos: 0,
        bit_buf: 0,
        bit_cnt: 0,
        out: Vec::with_capacity(max_out.min(1 << 16)),
        max_out,
    };
    loop {
        if s.full() {
            return Ok(s.out);
        }
        let last = s.bits(1)?;
        let r = match s.bits(2)? {
            0 => s.stored(),
            1 => s.fixed(),
            2 => s.dynamic(),
            _ => Err(InflateError::Invalid("block type 3")),
        };
        match r {
            Err(InflateError::Truncated) if s.full() => return Ok(s.out),
            Err(e) => return Err(e),
            Ok(()) => {}
        }
        if last == 1 {
            return Ok(s.out);
        }
    }
}
