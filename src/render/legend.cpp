// The viridis colormap, the legend bar and a 3 × 5 bitmap font for its numbers.

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "render/render_detail.hpp"
#include "tessera/render/render.hpp"

namespace tessera {

Rgb8 viridis(double t) {
  // Ten evenly spaced samples of matplotlib's viridis (t = 0, 1/9, ..., 1), joined by
  // straight segments: within about 3/255 of the full table, and exact at both ends.
  static constexpr std::uint8_t kSamples[10][3] = {
      {68, 1, 84},    {72, 40, 120},  {62, 73, 137},  {49, 104, 142}, {38, 130, 142},
      {31, 158, 137}, {53, 183, 121}, {110, 206, 88}, {181, 222, 43}, {253, 231, 37},
  };
  if (!(t > 0.0)) t = 0.0;  // also NaN
  if (t > 1.0) t = 1.0;
  const double s = t * 9.0;
  const int k = std::min(8, static_cast<int>(s));
  const double u = s - k;
  Rgb8 out{};
  for (int c = 0; c < 3; ++c) {
    const double v = (1.0 - u) * kSamples[k][c] + u * kSamples[k + 1][c];
    out[static_cast<std::size_t>(c)] = static_cast<std::uint8_t>(std::lround(v));
  }
  return out;
}

namespace detail {

namespace {

// One glyph: five rows of three bits, most significant bit = left column.
struct Glyph {
  char c;
  std::uint8_t rows[5];
};

constexpr Glyph kFont[] = {
    {'0', {7, 5, 5, 5, 7}}, {'1', {2, 6, 2, 2, 7}}, {'2', {7, 1, 7, 4, 7}}, {'3', {7, 1, 7, 1, 7}},
    {'4', {5, 5, 7, 1, 1}}, {'5', {7, 4, 7, 1, 7}}, {'6', {7, 4, 7, 5, 7}}, {'7', {7, 1, 1, 1, 1}},
    {'8', {7, 5, 7, 5, 7}}, {'9', {7, 5, 7, 1, 7}}, {'-', {0, 0, 7, 0, 0}}, {'+', {0, 2, 7, 2, 0}},
    {'.', {0, 0, 0, 0, 2}}, {'e', {3, 5, 7, 4, 3}},
};

const Glyph* find_glyph(char c) {
  for (const Glyph& g : kFont) {
    if (g.c == c) return &g;
  }
  return nullptr;
}

void fill_rect(Image& image, int x, int y, int w, int h, Rgb8 color) {
  for (int yy = std::max(0, y); yy < std::min(image.height, y + h); ++yy) {
    for (int xx = std::max(0, x); xx < std::min(image.width, x + w); ++xx) image.set(xx, yy, color);
  }
}

}  // namespace

int text_width(std::string_view text, int scale) {
  return text.empty() ? 0 : static_cast<int>(text.size()) * 4 * scale - scale;
}

void draw_text(Image& image, int x, int y, std::string_view text, int scale, Rgb8 color) {
  for (std::size_t i = 0; i < text.size(); ++i) {
    const Glyph* g = find_glyph(text[i]);
    if (g == nullptr) continue;
    const int gx = x + static_cast<int>(i) * 4 * scale;
    for (int row = 0; row < 5; ++row) {
      for (int col = 0; col < 3; ++col) {
        if ((g->rows[row] >> (2 - col)) & 1)
          fill_rect(image, gx + col * scale, y + row * scale, scale, scale, color);
      }
    }
  }
}

void draw_legend(Image& image, int x0, int width, double min_value, double max_value, Rgb8 text_color) {
  const int scale = std::max(1, std::min(image.width, image.height) / 240);
  const int bar_w = std::max(8, width / 4);
  const int bar_x = x0 + (width - bar_w) / 2;
  const int top = image.height / 8 + 8 * scale, bottom = image.height - image.height / 8 - 8 * scale;
  const int bar_h = std::max(2, bottom - top);
  for (int y = 0; y < bar_h; ++y) {
    // Top row is exactly the max colour, bottom row exactly the min colour.
    const Rgb8 c = viridis(bar_h > 1 ? 1.0 - static_cast<double>(y) / (bar_h - 1) : 0.5);
    fill_rect(image, bar_x, top + y, bar_w, 1, c);
  }
  char label[32];
  std::snprintf(label, sizeof label, "%.3g", max_value);
  draw_text(image, x0 + (width - text_width(label, scale)) / 2, top - 7 * scale, label, scale, text_color);
  std::snprintf(label, sizeof label, "%.3g", min_value);
  draw_text(image, x0 + (width - text_width(label, scale)) / 2, top + bar_h + 2 * scale, label, scale,
            text_color);
}

}  // namespace detail
}  // namespace tessera
