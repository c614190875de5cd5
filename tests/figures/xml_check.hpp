// A small XML well-formedness checker for the renderer's tests (C++ only, no parser library): the
// prolog, balanced and properly nested tags, quoted and unique attributes, only the five predefined
// entities and character references, no raw '<' or '&' in text or attribute values, valid UTF-8,
// exactly one root element. It is not a validating parser; it catches what a renderer can get
// wrong.
#pragma once

#include <cctype>
#include <cstdint>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <vector>

namespace taplab::test {

// How many times `what` occurs in `s`, not overlapping (counting elements, labels, markers).
inline std::size_t count(const std::string& s, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = s.find(what); at != std::string::npos; at = s.find(what, at + what.size()))
    ++n;
  return n;
}

struct XmlElement {
  std::string name;
  std::vector<std::pair<std::string, std::string>> attributes;  // values as written (escaped)
};

struct XmlCheck {
  std::optional<std::string> error;  // the first problem, with its byte offset
  std::string root;                  // the root element's name
  std::vector<XmlElement> elements;  // every start tag, in document order
};

namespace detail {

inline bool name_start(char c) {
  return std::isalpha(static_cast<unsigned char>(c)) || c == '_' || c == ':' ||
         static_cast<unsigned char>(c) >= 0x80;
}
inline bool name_char(char c) {
  return name_start(c) || std::isdigit(static_cast<unsigned char>(c)) || c == '-' || c == '.';
}

inline bool valid_utf8(std::string_view s, std::size_t& bad) {
  const auto* p = reinterpret_cast<const unsigned char*>(s.data());
  for (std::size_t i = 0; i < s.size();) {
    const unsigned char c = p[i];
    int len = c < 0x80 ? 1 : c >= 0xF0 && c <= 0xF4 ? 4 : c >= 0xE0 ? 3 : c >= 0xC2 ? 2 : 0;
    if (len == 0 || i + len > s.size()) {
      bad = i;
      return false;
    }
    std::uint32_t cp = len == 1 ? c : len == 2 ? c & 0x1F : len == 3 ? c & 0x0F : c & 0x07;
    for (int k = 1; k < len; ++k) {
      if ((p[i + k] & 0xC0) != 0x80) {
        bad = i;
        return false;
      }
      cp = (cp << 6) | (p[i + k] & 0x3F);
    }
    const bool forbidden = (cp < 0x20 && cp != 0x9 && cp != 0xA && cp != 0xD) ||
                           (cp >= 0xD800 && cp <= 0xDFFF) || cp == 0xFFFE || cp == 0xFFFF ||
                           (len == 2 && cp < 0x80) || (len == 3 && cp < 0x800) ||
                           (len == 4 && (cp < 0x10000 || cp > 0x10FFFF));
    if (forbidden) {
      bad = i;
      return false;
    }
    i += len;
  }
  return true;
}

// Character data or an attribute value: '&' must start a known entity, '<' must not appear.
inline std::optional<std::string> check_text(std::string_view t, std::size_t offset,
                                             char quote = 0) {
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (t[i] == '<') return "raw '<' at " + std::to_string(offset + i);
    if (quote && t[i] == quote) return "quote inside an attribute at " + std::to_string(offset + i);
    if (t[i] != '&') continue;
    const std::size_t semi = t.find(';', i);
    if (semi == std::string_view::npos) return "unterminated '&' at " + std::to_string(offset + i);
    const std::string_view ent = t.substr(i + 1, semi - i - 1);
    bool ok = ent == "amp" || ent == "lt" || ent == "gt" || ent == "quot" || ent == "apos";
    if (!ok && ent.size() >= 2 && ent[0] == '#') {
      const bool hex = ent[1] == 'x';
      const std::string_view digits = ent.substr(hex ? 2 : 1);
      ok = !digits.empty();
      for (char c : digits)
        ok = ok && (hex ? std::isxdigit(static_cast<unsigned char>(c))
                        : std::isdigit(static_cast<unsigned char>(c)));
    }
    if (!ok) return "unknown entity '&" + std::string(ent) + ";' at " + std::to_string(offset + i);
    i = semi;
  }
  return std::nullopt;
}

}  // namespace detail

inline XmlCheck check_xml(std::string_view doc) {
  XmlCheck out;
  auto fail = [&](std::string why) {
    out.error = std::move(why);
    return out;
  };
  std::size_t bad = 0;
  if (!detail::valid_utf8(doc, bad)) return fail("invalid UTF-8 or XML character at " + std::to_string(bad));
  if (doc.rfind("<?xml ", 0) != 0) return fail("no <?xml ...?> prolog");
  std::size_t i = doc.find("?>");
  if (i == std::string_view::npos) return fail("unterminated prolog");
  i += 2;
  std::vector<std::string> open;
  bool root_done = false;
  while (i < doc.size()) {
    const std::size_t lt = doc.find('<', i);
    const std::string_view text = doc.substr(i, lt == std::string_view::npos ? doc.npos : lt - i);
    if (open.empty()) {
      for (char c : text)
        if (!std::isspace(static_cast<unsigned char>(c)))
          return fail("text outside the root element at " + std::to_string(i));
    } else if (auto e = detail::check_text(text, i)) {
      return fail(*e);
    }
    if (lt == std::string_view::npos) break;
    i = lt;
    if (doc.compare(i, 4, "<!--") == 0) {
      const std::size_t end = doc.find("-->", i + 4);
      if (end == std::string_view::npos) return fail("unterminated comment");
      i = end + 3;
      continue;
    }
    const bool closing = doc.compare(i, 2, "</") == 0;
    std::size_t k = i + (closing ? 2 : 1);
    if (k >= doc.size() || !detail::name_start(doc[k]))
      return fail("bad tag name at " + std::to_string(k));
    const std::size_t name_begin = k;
    while (k < doc.size() && detail::name_char(doc[k])) ++k;
    const std::string name(doc.substr(name_begin, k - name_begin));
    if (closing) {
      while (k < doc.size() && std::isspace(static_cast<unsigned char>(doc[k]))) ++k;
      if (k >= doc.size() || doc[k] != '>') return fail("bad end tag at " + std::to_string(i));
      if (open.empty() || open.back() != name)
        return fail("</" + name + "> does not close <" + (open.empty() ? "" : open.back()) +
                    "> at " + std::to_string(i));
      open.pop_back();
      if (open.empty()) root_done = true;
      i = k + 1;
      continue;
    }
    if (root_done || (open.empty() && !out.root.empty()))
      return fail("a second root element at " + std::to_string(i));
    if (open.empty()) out.root = name;
    XmlElement el{name, {}};
    std::set<std::string> seen;
    bool self_closing = false;
    for (;;) {
      const std::size_t before = k;
      while (k < doc.size() && std::isspace(static_cast<unsigned char>(doc[k]))) ++k;
      if (k >= doc.size()) return fail("unterminated tag <" + name + ">");
      if (doc[k] == '>') {
        ++k;
        break;
      }
      if (doc.compare(k, 2, "/>") == 0) {
        self_closing = true;
        k += 2;
        break;
      }
      if (k == before) return fail("no space before an attribute at " + std::to_string(k));
      if (!detail::name_start(doc[k])) return fail("bad attribute name at " + std::to_string(k));
      const std::size_t a0 = k;
      while (k < doc.size() && detail::name_char(doc[k])) ++k;
      const std::string attr(doc.substr(a0, k - a0));
      if (!seen.insert(attr).second) return fail("attribute " + attr + " twice in <" + name + ">");
      if (k >= doc.size() || doc[k] != '=') return fail("attribute " + attr + " without a value");
      ++k;
      if (k >= doc.size() || (doc[k] != '"' && doc[k] != '\''))
        return fail("unquoted attribute " + attr + " at " + std::to_string(k));
      const char q = doc[k];
      const std::size_t end = doc.find(q, k + 1);
      if (end == std::string_view::npos) return fail("unterminated attribute " + attr);
      const std::string_view value = doc.substr(k + 1, end - k - 1);
      if (auto e = detail::check_text(value, k + 1, q)) return fail(*e);
      el.attributes.emplace_back(attr, std::string(value));
      k = end + 1;
    }
    out.elements.push_back(std::move(el));
    if (!self_closing) open.push_back(name);
    else if (open.empty()) root_done = true;
    i = k;
  }
  if (!open.empty()) return fail("<" + open.back() + "> is never closed");
  if (out.root.empty()) return fail("no root element");
  return out;
}

}  // namespace taplab::test
