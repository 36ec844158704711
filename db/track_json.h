// The default implementations of TrackStore's JSON methods (AppendTrackPoints, ScanTrackJson):
// core's one Fix encoding (core/fix_json.h) of the fixes a store reads back. The fix text is the
// store's format (SqliteTrackStore keeps it with each row and hands it on without re-encoding);
// REST bodies around it are written in server/wire.h.
#pragma once

#include "db/track_store.h"
