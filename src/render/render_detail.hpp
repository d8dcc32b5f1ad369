#pragma once
// Private pieces of the renderer: the legend bar and its tiny bitmap font.

#include <string_view>

#include "tessera/render/render.hpp"

namespace tessera::detail {

/// Draws `text` (digits, '-', '+', '.', 'e'; other characters leave a blank) with a 3 × 5
/// pixel font scaled by `scale`, top-left corner at (x, y), clipped to the image.
void draw_text(Image& image, int x, int y, std::string_view text, int scale, Rgb8 color);
/// Width in pixels of `text` drawn by draw_text.
int text_width(std::string_view text, int scale);

/// A vertical viridis bar in the strip [x0, x0 + width) of the image, max at the top and min
/// at the bottom, labelled with both values.
void draw_legend(Image& image, int x0, int width, double min_value, double max_value, Rgb8 text_color);

}  // namespace tessera::detail
