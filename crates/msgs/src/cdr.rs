//! CDR (little-endian, plain encapsulation) as ROS 2 writes it, as a serde data format.
//!
//! Layout rules (OMG CDR, XCDR1 as used by rmw_fastrtps, rmw_cyclonedds and rmw_zenoh):
//! a 4-byte encapsulation header `00 01 00 00`; every primitive aligned to its own size,
//! counted from the first byte after the header; strings as a `uint32` length that counts
//! the terminating NUL, the bytes, then the NUL; sequences as a `uint32` count then the
//! elements; fixed-size arrays (serde tuples) with no count; `bool` as one byte.
//!
//! Encoding runs twice over the message: once to count bytes, once to write into a buffer
//! allocated to the exact size, so a large payload (an image) is copied exactly once.

use serde::de::{self, DeserializeSeed, IntoDeserializer, SeqAccess, Visitor};
use serde::ser::{self, Serialize};

use crate::error::{Error, Result};

/// The encapsulation header of little-endian plain CDR.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// The encapsulation header of big-endian plain CDR (recognised only to be refused clearly).
const CDR_BE_HEADER: [u8; 4] = [0x00, 0x00, 0x00, 0x00];
const HEADER_LEN: usize = 4;

/// Serializes `value` into a new buffer: encapsulation header followed by the CDR body.
pub fn to_vec<T: Serialize + ?Sized>(value: &T) -> Result<Vec<u8>> {
    let mut counter = CdrSerializer { sink: Counter(HEADER_LEN) };
    value.serialize(&mut counter)?;
    let mut buf = Vec::with_capacity(counter.sink.0);
    buf.extend_from_slice(&CDR_LE_HEADER);
    let mut writer = CdrSerializer { sink: Writer(buf) };
    value.serialize(&mut writer)?;
    Ok(writer.sink.0)
}

/// Deserializes a value from a buffer that starts with the encapsulation header.
pub fn from_slice<'de, T: de::Deserialize<'de>>(bytes: &'de [u8]) -> Result<T> {
    if bytes.len() < HEADER_LEN {
        return Err(Error::Truncated { needed: HEADER_LEN, offset: 0, available: bytes.len() });
    }
    let header = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if header == CDR_BE_HEADER {
        return Err(Error::BigEndian);
    }
    if header[..2] != CDR_LE_HEADER[..2] {
        return Err(Error::BadHeader(header));
    }
    let mut de = CdrDeserializer { bytes, pos: HEADER_LEN };
    let value = T::deserialize(&mut de)?;
    // Writers may pad the body to a multiple of four; anything beyond that is not this type.
    let trailing = bytes.len() - de.pos;
    if trailing >= 4 {
        return Err(Error::TrailingBytes(trailing));
    }
    Ok(value)
}

/// Where serialized bytes go: a byte counter (first pass) or a buffer (second pass).
trait Sink {
    fn len(&self) -> usize;
    fn put(&mut self, bytes: &[u8]);
    fn pad(&mut self, n: usize);
}

struct Counter(usize);

impl Sink for Counter {
    fn len(&self) -> usize {
        self.0
    }
    fn put(&mut self, bytes: &[u8]) {
        self.0 += bytes.len();
    }
    fn pad(&mut self, n: usize) {
        self.0 += n;
    }
}

struct Writer(Vec<u8>);

impl Sink for Writer {
    fn len(&self) -> usize {
        self.0.len()
    }
    fn put(&mut self, bytes: &[u8]) {
        self.0.extend_from_slice(bytes);
    }
    fn pad(&mut self, n: usize) {
        self.0.resize(self.0.len() + n, 0);
    }
}

struct CdrSerializer<S> {
    sink: S,
}

impl<S: Sink> CdrSerializer<S> {
    fn align(&mut self, size: usize) {
        let offset = self.sink.len() - HEADER_LEN;
        let rem = offset % size;
        if rem != 0 {
            self.sink.pad(size - rem);
        }
    }

    fn put_aligned(&mut self, bytes: &[u8]) {
        self.align(bytes.len());
        self.sink.put(bytes);
    }

    fn put_len(&mut self, len: usize) -> Result<()> {
        let len = u32::try_from(len).map_err(|_| Error::TooLong(len))?;
        self.put_aligned(&len.to_le_bytes());
        Ok(())
    }
}

macro_rules! ser_primitive {
    ($name:ident, $ty:ty) => {
        fn $name(self, v: $ty) -> Result<()> {
            self.put_aligned(&v.to_le_bytes());
            Ok(())
        }
    };
}

impl<S: Sink> ser::Serializer for &mut CdrSerializer<S> {
    type Ok = ();
    type Error = Error;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = ser::Impossible<(), Error>;
    type SerializeMap = ser::Impossible<(), Error>;
    type SerializeStruct = Self;
    type SerializeStructVariant = ser::Impossible<(), Error>;

    fn serialize_bool(self, v: bool) -> Result<()> {
        self.sink.put(&[u8::from(v)]);
        Ok(())
    }
    ser_primitive!(serialize_i8, i8);
    ser_primitive!(serialize_i16, i16);
    ser_primitive!(serialize_i32, i32);
    ser_primitive!(serialize_i64, i64);
    ser_primitive!(serialize_u8, u8);
    ser_primitive!(serialize_u16, u16);
    ser_primitive!(serialize_u32, u32);
    ser_primitive!(serialize_u64, u64);
    ser_primitive!(serialize_f32, f32);
    ser_primitive!(serialize_f64, f64);

    fn serialize_char(self, _v: char) -> Result<()> {
        Err(Error::Unsupported("char"))
    }
    fn serialize_str(self, v: &str) -> Result<()> {
        self.put_len(v.len() + 1)?;
        self.sink.put(v.as_bytes());
        self.sink.put(&[0]);
        Ok(())
    }
    fn serialize_bytes(self, v: &[u8]) -> Result<()> {
        self.put_len(v.len())?;
        self.sink.put(v);
        Ok(())
    }
    fn serialize_none(self) -> Result<()> {
        Err(Error::Unsupported("Option"))
    }
    fn serialize_some<T: Serialize + ?Sized>(self, _value: &T) -> Result<()> {
        Err(Error::Unsupported("Option"))
    }
    fn serialize_unit(self) -> Result<()> {
        Ok(())
    }
    fn serialize_unit_struct(self, _name: &'static str) -> Result<()> {
        Ok(())
    }
    fn serialize_unit_variant(self, _name: &'static str, index: u32, _variant: &'static str) -> Result<()> {
        // CDR enums are 32-bit.
        self.put_aligned(&index.to_le_bytes());
        Ok(())
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(self, _name: &'static str, value: &T) -> Result<()> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _value: &T,
    ) -> Result<()> {
        Err(Error::Unsupported("enum with data"))
    }
    fn serialize_seq(self, len: Option<usize>) -> Result<Self> {
        let len = len.ok_or(Error::Unsupported("sequence of unknown length"))?;
        self.put_len(len)?;
        Ok(self)
    }
    fn serialize_tuple(self, _len: usize) -> Result<Self> {
        Ok(self)
    }
    fn serialize_tuple_struct(self, _name: &'static str, _len: usize) -> Result<Self> {
        Ok(self)
    }
    fn serialize_tuple_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self::SerializeTupleVariant> {
        Err(Error::Unsupported("enum with data"))
    }
    fn serialize_map(self, _len: Option<usize>) -> Result<Self::SerializeMap> {
        Err(Error::Unsupported("map"))
    }
    fn serialize_struct(self, _name: &'static str, _len: usize) -> Result<Self> {
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self::SerializeStructVariant> {
        Err(Error::Unsupported("enum with data"))
    }
    fn is_human_readable(&self) -> bool {
        false
    }
}

impl<S: Sink> ser::SerializeSeq for &mut CdrSerializer<S> {
    type Ok = ();
    type Error = Error;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<()> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<()> {
        Ok(())
    }
}

impl<S: Sink> ser::SerializeTuple for &mut CdrSerializer<S> {
    type Ok = ();
    type Error = Error;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<()> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<()> {
        Ok(())
    }
}

impl<S: Sink> ser::SerializeTupleStruct for &mut CdrSerializer<S> {
    type Ok = ();
    type Error = Error;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<()> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<()> {
        Ok(())
    }
}

impl<S: Sink> ser::SerializeStruct for &mut CdrSerializer<S> {
    type Ok = ();
    type Error = Error;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, _key: &'static str, value: &T) -> Result<()> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<()> {
        Ok(())
    }
}

struct CdrDeserializer<'de> {
    bytes: &'de [u8],
    pos: usize,
}

impl<'de> CdrDeserializer<'de> {
    fn align(&mut self, size: usize) -> Result<()> {
        let rem = (self.pos - HEADER_LEN) % size;
        if rem != 0 {
            self.take(size - rem)?;
        }
        Ok(())
    }

    fn take(&mut self, n: usize) -> Result<&'de [u8]> {
        let end = self.pos.checked_add(n).filter(|&end| end <= self.bytes.len());
        let Some(end) = end else {
            return Err(Error::Truncated { needed: n, offset: self.pos, available: self.bytes.len() - self.pos });
        };
        let out = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(out)
    }

    fn take_array<const N: usize>(&mut self) -> Result<[u8; N]> {
        self.align(N)?;
        let slice = self.take(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(slice);
        Ok(out)
    }

    fn read_len(&mut self) -> Result<usize> {
        Ok(u32::from_le_bytes(self.take_array::<4>()?) as usize)
    }

    fn read_str(&mut self) -> Result<&'de str> {
        let offset = self.pos;
        let len = self.read_len()?;
        if len == 0 {
            // Some writers encode the empty string without its NUL.
            return Ok("");
        }
        let raw = self.take(len)?;
        let (text, nul) = raw.split_at(len - 1);
        if nul != [0] {
            return Err(Error::UnterminatedString { offset });
        }
        std::str::from_utf8(text).map_err(|_| Error::InvalidUtf8 { offset })
    }
}

macro_rules! de_primitive {
    ($name:ident, $visit:ident, $ty:ty) => {
        fn $name<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
            let bytes = self.take_array::<{ std::mem::size_of::<$ty>() }>()?;
            visitor.$visit(<$ty>::from_le_bytes(bytes))
        }
    };
}

impl<'de> de::Deserializer<'de> for &mut CdrDeserializer<'de> {
    type Error = Error;

    fn deserialize_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value> {
        Err(Error::Unsupported("self-describing decode (CDR carries no type information)"))
    }
    fn deserialize_bool<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let offset = self.pos;
        match self.take(1)?[0] {
            0 => visitor.visit_bool(false),
            1 => visitor.visit_bool(true),
            value => Err(Error::InvalidBool { offset, value }),
        }
    }
    de_primitive!(deserialize_i8, visit_i8, i8);
    de_primitive!(deserialize_i16, visit_i16, i16);
    de_primitive!(deserialize_i32, visit_i32, i32);
    de_primitive!(deserialize_i64, visit_i64, i64);
    de_primitive!(deserialize_u8, visit_u8, u8);
    de_primitive!(deserialize_u16, visit_u16, u16);
    de_primitive!(deserialize_u32, visit_u32, u32);
    de_primitive!(deserialize_u64, visit_u64, u64);
    de_primitive!(deserialize_f32, visit_f32, f32);
    de_primitive!(deserialize_f64, visit_f64, f64);

    fn deserialize_char<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value> {
        Err(Error::Unsupported("char"))
    }
    fn deserialize_str<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        visitor.visit_borrowed_str(self.read_str()?)
    }
    fn deserialize_string<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        self.deserialize_str(visitor)
    }
    fn deserialize_bytes<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let len = self.read_len()?;
        visitor.visit_borrowed_bytes(self.take(len)?)
    }
    fn deserialize_byte_buf<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        self.deserialize_bytes(visitor)
    }
    fn deserialize_option<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value> {
        Err(Error::Unsupported("Option"))
    }
    fn deserialize_unit<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        visitor.visit_unit()
    }
    fn deserialize_unit_struct<V: Visitor<'de>>(self, _name: &'static str, visitor: V) -> Result<V::Value> {
        visitor.visit_unit()
    }
    fn deserialize_newtype_struct<V: Visitor<'de>>(self, _name: &'static str, visitor: V) -> Result<V::Value> {
        visitor.visit_newtype_struct(self)
    }
    fn deserialize_seq<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value> {
        let len = self.read_len()?;
        // A count larger than the bytes left cannot be honest: refuse before allocating.
        let available = self.bytes.len() - self.pos;
        if len > available {
            return Err(Error::Truncated { needed: len, offset: self.pos, available });
        }
        visitor.visit_seq(Elements { de: self, left: len })
    }
    fn deserialize_tuple<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value> {
        visitor.visit_seq(Elements { de: self, left: len })
    }
    fn deserialize_tuple_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        len: usize,
        visitor: V,
    ) -> Result<V::Value> {
        self.deserialize_tuple(len, visitor)
    }
    fn deserialize_map<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value> {
        Err(Error::Unsupported("map"))
    }
    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value> {
        self.deserialize_tuple(fields.len(), visitor)
    }
    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value> {
        let index = u32::from_le_bytes(self.take_array::<4>()?);
        visitor.visit_enum(index.into_deserializer())
    }
    fn deserialize_identifier<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value> {
        Err(Error::Unsupported("identifier"))
    }
    fn deserialize_ignored_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value> {
        Err(Error::Unsupported("ignored field"))
    }
    fn is_human_readable(&self) -> bool {
        false
    }
}

struct Elements<'a, 'de> {
    de: &'a mut CdrDeserializer<'de>,
    left: usize,
}

impl<'de> SeqAccess<'de> for Elements<'_, 'de> {
    type Error = Error;
    fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>> {
        if self.left == 0 {
            return Ok(None);
        }
        self.left -= 1;
        seed.deserialize(&mut *self.de).map(Some)
    }
    fn size_hint(&self) -> Option<usize> {
        Some(self.left)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::{Deserialize, Serialize};

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Mixed {
        a: u8,
        b: f64,
        c: String,
        d: Vec<u16>,
        e: [i32; 2],
        f: bool,
    }

    #[test]
    fn aligns_each_primitive_from_the_end_of_the_header() {
        let value = Mixed { a: 7, b: 1.5, c: "hi".into(), d: vec![1, 2], e: [-1, 3], f: true };
        let bytes = to_vec(&value).unwrap();
        let mut expected = CDR_LE_HEADER.to_vec();
        expected.push(7); // a at 0
        expected.extend([0; 7]); // pad to 8
        expected.extend(1.5f64.to_le_bytes()); // b at 8
        expected.extend(3u32.to_le_bytes()); // c length incl. NUL, at 16
        expected.extend(b"hi\0"); // 20..23
        expected.push(0); // pad to 24
        expected.extend(2u32.to_le_bytes()); // d count at 24
        expected.extend([1, 0, 2, 0]); // 28..32
        expected.extend((-1i32).to_le_bytes()); // e, no count
        expected.extend(3i32.to_le_bytes());
        expected.push(1); // f
        assert_eq!(bytes, expected);
        assert_eq!(from_slice::<Mixed>(&bytes).unwrap(), value);
    }

    #[test]
    fn refuses_truncated_big_endian_and_padded_garbage() {
        let value = Mixed { a: 1, b: 2.0, c: "x".into(), d: vec![], e: [0, 0], f: false };
        let bytes = to_vec(&value).unwrap();
        for cut in [0, 3, 5, 12, bytes.len() - 1] {
            assert!(from_slice::<Mixed>(&bytes[..cut]).is_err(), "cut at {cut} decoded");
        }
        let mut be = bytes.clone();
        be[1] = 0;
        assert!(matches!(from_slice::<Mixed>(&be), Err(Error::BigEndian)));
        let mut long = bytes.clone();
        long.extend([0; 8]);
        assert!(matches!(from_slice::<Mixed>(&long), Err(Error::TrailingBytes(8))));
        let mut bad_bool = bytes;
        let last = bad_bool.len() - 1;
        bad_bool[last] = 9;
        assert!(matches!(from_slice::<Mixed>(&bad_bool), Err(Error::InvalidBool { value: 9, .. })));
    }

    #[test]
    fn a_huge_sequence_count_is_refused_without_allocating() {
        let mut bytes = CDR_LE_HEADER.to_vec();
        bytes.extend(u32::MAX.to_le_bytes());
        assert!(matches!(from_slice::<Vec<u64>>(&bytes), Err(Error::Truncated { .. })));
    }
}
