/**
 * @file text.h
 * @brief Number formatting of tagloc_registration's messages: the one of the core library (internal header).
 */
#pragma once

#include "tagloc_localisation/text.h"
